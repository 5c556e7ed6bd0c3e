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


def units_of(units):
    """A unit (anything with ``get(key)``) or a sequence of them, as a list (one per lane)."""
    return [units] if hasattr(units, 'get') else list(units)


def stack(units, key):
    """The float value of dotted unit key ``key`` of each unit, as an (n,) array."""
    return np.array([u.get(key) for u in units_of(units)], dtype=float)
