"""numba compilation of the kernels, with a cache that never runs stale machine code.

numba compiles a kernel to machine code (issue #5: numpy's per-call overhead limited one axle
to about 10 k samples/s); without numba, or with ``ADHESION_NO_JIT=1``, the very same Python
runs (same results; about 100 times slower over blocks, 2-12 times per sample).

The kernels use numba's ``numpy`` error model: a float division by zero gives +-inf or NaN as
IEEE 754 (and numpy) define it, an integer one 0, instead of raising ZeroDivisionError as the
default ``python`` model does. A kernel runs inside the node's subscription callback, so a
raise there ends the node; a non-finite value instead reaches the divergence watch
(``watch.diverged``), which resets that axle and counts it, and the gate, which rejects and
counts non-finite inputs (docs/architecture.md, "Errors inside the kernels"). The model also
spares every division its zero test.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable, Iterable
from pathlib import Path
from types import ModuleType

try:
    if os.environ.get("ADHESION_NO_JIT", "") not in ("", "0"):
        raise ImportError("ADHESION_NO_JIT set")
    import numba

    plain_jit = numba.njit(cache=True, nogil=True, error_model="numpy")
    COMPILED = True
except ImportError:
    def plain_jit(function):
        return function

    COMPILED = False


def _sources(modules: Iterable[ModuleType]) -> list[Path]:
    """The source files of ``modules``: a module's file; every ``*.py`` of a package."""
    paths = []
    for module in modules:
        if hasattr(module, "__path__"):
            paths += sorted(p for folder in module.__path__ for p in Path(folder).glob("*.py"))
        else:
            paths.append(Path(module.__file__))
    return paths


def jit_keyed(paths: Iterable[Path]) -> Callable:
    """``jit`` whose cache is also keyed by the source of each of ``paths``. numba keys a
    function's cache by the source of its own file only, and the cached machine code holds
    its callees (and the module constants it reads) as they were compiled: after a change of
    a callee's file alone (an upgrade, a checkout) the caller would run the old callee. Where
    numba's cache is not laid out as this expects (as in numba 0.68:
    ``Dispatcher._cache._cache_file._source_stamp``), the function is not cached (compiled in
    each process: slower start, never stale); so too where a source cannot be read."""
    paths = tuple(paths)

    def decorate(function):
        dispatcher = plain_jit(function)
        if COMPILED:
            try:
                digests = tuple(hashlib.sha256(p.read_bytes()).digest() for p in paths)
                cache_file = dispatcher._cache._cache_file
                cache_file._source_stamp = (cache_file._source_stamp, digests)
            except (AttributeError, OSError, TypeError):
                from numba.core.caching import NullCache
                dispatcher._cache = NullCache()
        return dispatcher
    return decorate


def jit_calling(*modules: ModuleType) -> Callable:
    """``jit`` for a function that calls compiled functions of other ``modules`` (a package:
    all of its files), keyed by their sources (``jit_keyed``)."""
    return jit_keyed(_sources(modules))


#: ``jit`` of this package's kernels: keyed by the source of every file of the package, since
#: they call one another and read each other's constants.
jit = jit_keyed(sorted(Path(__file__).parent.glob("*.py")))
