"""The one check of a configured number (no ROS): finite, of a number type, within a bound."""

from __future__ import annotations

import math


def checked_number(name: str, value: object, *, positive: bool = False,
                   non_negative: bool = False, note: str = "") -> float:
    """``value`` as a float.

    Raises:
        ValueError: ``<name> must be a finite number[ > 0| >= 0][ note], got <value>`` when it
            is a bool, not an int/float, not finite, or (``positive``) <= 0, or
            (``non_negative``) < 0.
    """
    bound = " > 0" if positive else " >= 0" if non_negative else ""
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value) or (positive and value <= 0) \
            or (non_negative and value < 0):
        raise ValueError(f"{name} must be a finite number{bound}{note}, got {value!r}")
    return float(value)
