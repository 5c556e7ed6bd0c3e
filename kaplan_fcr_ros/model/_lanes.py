"""Helpers for per-lane parameters."""

import numpy as np


def lanes(value, n, name):
    """Broadcast a scalar or per-lane sequence to a float array of shape (n,)."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        return np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f'{name}: expected a scalar or {n} lane values, got shape {arr.shape}')
    return arr.copy()
