"""The import rules of docs/architecture.md, checked on every import statement of every module
(also those inside functions and under TYPE_CHECKING)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ROS = ("rclpy", "rosgraph_msgs", "sensor_msgs", "std_msgs", "builtin_interfaces",
       "adhesion_msgs", "rcl_interfaces", "lifecycle_msgs", "diagnostic_msgs")
SENSOR = "adhesion_sensor"

#: layer -> imports it must not make (prefixes)
FORBIDDEN = {
    f"{SENSOR}.core": (f"{SENSOR}.io", f"{SENSOR}.nodes", f"{SENSOR}.tools", "adhesion_sim",
                       "rosbags", "dask", "distributed", "pyarrow", *ROS),
    f"{SENSOR}.io": (f"{SENSOR}.nodes", f"{SENSOR}.tools", "adhesion_sim", "dask", *ROS),
    f"{SENSOR}.nodes": (f"{SENSOR}.tools", "adhesion_sim"),
    f"{SENSOR}.security": (f"{SENSOR}.core", f"{SENSOR}.io", f"{SENSOR}.nodes",
                           f"{SENSOR}.tools", "adhesion_sim", "rosbags", "numpy", *ROS),
    "adhesion_sim": (f"{SENSOR}.tools",),
}


def _modules() -> list[tuple[str, Path]]:
    found = []
    for package in (SENSOR, "adhesion_sim"):
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            found.append((".".join(p for p in parts if p != "__init__"), path))
    return found


def _imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names.add(node.module)
            names |= {f"{node.module}.{a.name}" for a in node.names}
    return names


def _layer(module: str) -> str | None:
    for layer in FORBIDDEN:
        if module == layer or module.startswith(layer + "."):
            return layer
    return None


@pytest.mark.parametrize("module, path", _modules(), ids=[m for m, _ in _modules()])
def test_module_imports_follow_the_layers(module, path):
    layer = _layer(module)
    if layer is None:       # adhesion_sensor.tools and the package roots: anything
        return
    bad = sorted(name for name in _imports(path)
                 if any(name == f or name.startswith(f + ".") for f in FORBIDDEN[layer]))
    assert not bad, f"{module} ({layer}) imports {bad}"


def test_every_module_is_in_a_layer_folder():
    flat = sorted(p.name for p in (ROOT / SENSOR).glob("*.py") if p.name != "__init__.py")
    assert flat == [], f"modules outside the layer folders: {flat}"
    assert {p.name for p in (ROOT / SENSOR).iterdir() if (p / "__init__.py").exists()} \
        == {"core", "io", "nodes", "security", "tools"}


def test_the_rules_see_a_violation(tmp_path):
    """The scanner finds imports inside functions and under TYPE_CHECKING."""
    bad = tmp_path / "bad.py"
    bad.write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                   "    from adhesion_sim.physics import PlantTruth\n"
                   "def f():\n    import rclpy\n    from adhesion_sensor import tools\n")
    assert {"adhesion_sim.physics", "rclpy", "adhesion_sensor.tools"} <= _imports(bad)


def _import_cycles(modules: dict[str, set[str]]) -> set[tuple[str, ...]]:
    """The sets of modules that import each other in a circle (type-only imports included)."""
    graph = {m: {d for d in deps if d in modules and d != m} for m, deps in modules.items()}
    cycles, done = set(), set()

    def visit(module, path):
        for dep in graph[module]:
            if dep in path:
                cycles.add(tuple(sorted(path[path.index(dep):])))
            elif (module, dep) not in done:
                done.add((module, dep))
                visit(dep, [*path, dep])

    for module in graph:
        visit(module, [module])
    return cycles


def test_no_module_imports_itself_through_others():
    """No import circle between the package's modules (issue #27: estimator -> observer ->
    peak -> observer was one)."""
    modules = {module: _imports(path) for module, path in _modules()}
    assert _import_cycles(modules) == set()
    circle = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}      # the check itself
    assert _import_cycles(circle) == {("a", "b", "c")}
