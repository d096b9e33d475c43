"""Per-axle arrays: scalars or per-axle values as the contiguous float/bool arrays the
compiled kernels take (no ROS, no estimator)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def as_block(value: ArrayLike, shape: tuple, dtype: type = float) -> np.ndarray:
    """A C-contiguous array of ``shape`` holding ``value`` (broadcast when it is smaller)."""
    array = np.asarray(value, dtype)
    if array.shape == shape:
        return np.ascontiguousarray(array)
    if shape[0] == 1 and array.shape == shape[1:]:      # one sample of every axle
        return np.ascontiguousarray(array).reshape(shape)
    return np.ascontiguousarray(np.broadcast_to(array, shape))


def as_axles(value: ArrayLike, n: int, dtype: type = float) -> np.ndarray:
    """A contiguous length-n array of ``value`` (a scalar or per-axle values)."""
    return as_block(value, (n,), dtype)
