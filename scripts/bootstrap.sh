#!/usr/bin/env bash
# Idempotent set-up shared by the README's two commands (scripts/demo.sh, scripts/test.sh):
#   1. .venv with the pinned wheels of requirements.lock (re-installed when the lock changes),
#   2. the ROS wheels' hard-coded CMake paths repaired for this machine,
#   3. msg_defs (adhesion_msgs) built with CMake and installed into .venv (rebuilt when a file
#      under msg_defs/ changes),
#   4. this package installed editable (re-installed when setup.py/setup.cfg/package.xml change),
#   5. a check that the interfaces import,
#   6. the estimator, message-lane and plant kernels compiled into numba's cache (loaded from
#      it later).
# A re-run with nothing changed only compares stamps and takes a second or two.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
venv="$root/.venv"
py="$venv/bin/python"
t0=$SECONDS

digest() { cat "$@" | sha256sum | cut -d' ' -f1; }
stamp_ok() { [ -f "$venv/.stamp-$1" ] && [ "$(cat "$venv/.stamp-$1")" = "$2" ]; }
stamp_set() { echo "$2" >"$venv/.stamp-$1"; }

if [ ! -x "$py" ]; then
  base_python="$(command -v python3.11 || command -v python3)"
  echo "[bootstrap] creating .venv with $base_python"
  "$base_python" -m venv "$venv"
fi

lock_hash="$(digest requirements.lock)"
if ! stamp_ok deps "$lock_hash"; then
  echo "[bootstrap] installing pinned dependencies (requirements.lock)"
  "$py" -m pip install --quiet --disable-pip-version-check -r requirements.lock
  # The wheels' exported CMake files name the wheel build machine's Python and numpy include
  # directories; point them at this interpreter's (see docs/setup.md "Set-up details").
  "$py" - <<'PY'
import pathlib, sys, sysconfig
import numpy
prefix = pathlib.Path(sys.prefix) / "share"
fixes = {
    "/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include": numpy.get_include(),
    "/opt/python/cp311-cp311/include/python3.11": sysconfig.get_paths()["include"],
}
changed = 0
for path in prefix.rglob("*.cmake"):
    text = path.read_text(errors="surrogateescape")
    new = text
    for old, real in fixes.items():
        new = new.replace(old, real)
    if new != text:
        path.write_text(new, errors="surrogateescape")
        changed += 1
print(f"[bootstrap] repaired hard-coded paths in {changed} CMake files")
PY
  rm -f "$venv"/.stamp-msgs "$venv"/.stamp-pkg
  stamp_set deps "$lock_hash"
fi

msgs_hash="$(find msg_defs -type f -print0 | sort -z | xargs -0 cat | sha256sum | cut -d' ' -f1)"
if ! stamp_ok msgs "$msgs_hash"; then
  echo "[bootstrap] building msg_defs (adhesion_msgs)"
  build="$root/build/msg_defs"
  mkdir -p "$root/build"
  rm -rf "$build"
  cmake -S msg_defs -B "$build" -DCMAKE_PREFIX_PATH="$venv" -DCMAKE_INSTALL_PREFIX="$venv" \
    -DPython3_EXECUTABLE="$py" -DBUILD_TESTING=OFF >"$root/build/msg_defs.log" 2>&1 \
    && cmake --build "$build" -j2 >>"$root/build/msg_defs.log" 2>&1 \
    && cmake --install "$build" >>"$root/build/msg_defs.log" 2>&1 \
    || { echo "[bootstrap] msg_defs build failed; last lines of build/msg_defs.log:" >&2;
         tail -n 30 "$root/build/msg_defs.log" >&2; exit 1; }
  stamp_set msgs "$msgs_hash"
fi

pkg_hash="$(digest setup.py setup.cfg package.xml pyproject.toml)"
if ! stamp_ok pkg "$pkg_hash"; then
  echo "[bootstrap] installing adhesion_sensor (editable)"
  "$py" -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
  stamp_set pkg "$pkg_hash"
fi

"$py" -c "from adhesion_msgs.msg import AdhesionEstimate, PlantState" \
  || { echo "[bootstrap] adhesion_msgs does not import" >&2; exit 1; }
# compile the observer's kernels, the node's message lane and the plant's integrator into
# numba's cache once (about 2 s, 5-15 s and 2 s), not in every node (tools/warm_up.py)
"$venv/bin/adhesion-warm-up" || { echo "[bootstrap] the kernels do not compile" >&2; exit 1; }
echo "[bootstrap] ready in $((SECONDS - t0)) s"
