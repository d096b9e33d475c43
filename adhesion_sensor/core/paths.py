"""Where installed data lives: share/<package>/ of the venv or of an ament prefix."""

from __future__ import annotations

import os
import sys
from pathlib import Path

SOURCE_ROOT = Path(__file__).resolve().parents[2]


def share_candidates(package: str, *parts: str) -> list[Path]:
    """share/<package>/<parts> under sys.prefix and every AMENT_PREFIX_PATH entry, in order."""
    ament = os.environ.get("AMENT_PREFIX_PATH", "")
    prefixes = [Path(sys.prefix), *(Path(p) for p in ament.split(os.pathsep) if p)]
    return [prefix / "share" / package / Path(*parts) for prefix in prefixes]
