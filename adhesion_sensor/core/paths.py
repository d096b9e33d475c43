"""Where installed data lives: share/<package>/ of the venv or of an ament prefix."""

from __future__ import annotations

import os
import sys
from pathlib import Path

SOURCE_ROOT = Path(__file__).resolve().parents[2]


def own_prefix() -> Path | None:
    """The prefix this package is installed under (<prefix>/lib/pythonX.Y/site-packages), as
    in a colcon install or a venv; None for a source checkout."""
    packages = SOURCE_ROOT
    if packages.name in ("site-packages", "dist-packages") and packages.parent.parent.name in (
            "lib", "lib64"):
        return packages.parents[2]
    return None


def share_candidates(package: str, *parts: str) -> list[Path]:
    """share/<package>/<parts> under sys.prefix, this package's own install prefix (before
    its workspace is sourced, as while ``colcon build`` warms it up) and every
    AMENT_PREFIX_PATH entry, in order."""
    ament = os.environ.get("AMENT_PREFIX_PATH", "")
    own = own_prefix()
    prefixes = [Path(sys.prefix), *([own] if own else []),
                *(Path(p) for p in ament.split(os.pathsep) if p)]
    return [prefix / "share" / package / Path(*parts) for prefix in prefixes]
