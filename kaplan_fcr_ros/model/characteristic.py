"""
Turbine characteristic and combination (cam) curve.

Steady-state power as a 2-D table over guide-vane opening ``Y`` and runner angle ``alpha``
(101 x 101 points on [0, 1]^2, bilinear interpolation), in pu of ``P_nom``:
``P_ss(Y, alpha) = M(Y, alpha) * h_act/h_nom + P0(Y, alpha)``, negative values set to zero.
The combination curve takes, for each of the 101 GV values, the ``alpha`` with the highest
``P_ss``, fits a fifth-order polynomial and clips it to [0, 1] (docs/model.md).

File formats a user can load (``load_characteristic``):

* NPZ with arrays ``M`` and ``P0`` (101 x 101, rows = GV, columns = alpha), or with ``P_ss``
  (101 x 101) and scalar ``head_m`` (the head at which ``P_ss`` was measured; ``P0`` = 0).
* CSV: 101 rows of 101 comma-separated values of ``P_ss`` in pu at the unit's nominal head
  (rows = GV 0..1, columns = alpha 0..1); lines starting with ``#`` are comments.
"""

import io
import re
import zipfile
import zlib
from pathlib import Path

import numpy as np

from ..input_files import CHARACTERISTIC_BYTES, check_file, read_bytes, read_text

GRID = 101
AXIS = np.linspace(0.0, 1.0, GRID)


def cam_angle(gv, coefficients):
    """
    The combination (cam) curve: runner angle (pu) for GV opening(s) ``gv``, the polynomial
    ``coefficients`` (highest power first, as fitted by
    :meth:`TurbineCharacteristic.combination_coefficients`) clipped to [0, 1].

    The one cam of the numpy model (the plant block, ``cam_power``, the capacities); the
    compiled core steps the same operations (sim/kernel.py ``_cam``). Horner's scheme from the
    highest power, the operations of ``numpy.polyval``; plain floats in give a float out.
    """
    a = coefficients[0]
    for coefficient in coefficients[1:]:
        a = a * gv + coefficient
    if isinstance(a, float):
        return min(max(a, 0.0), 1.0)
    return np.minimum(np.maximum(a, 0.0), 1.0)


class TurbineCharacteristic:
    """
    Two-table Kaplan characteristic with head scaling and its combination curve.

    Parameters
    ----------
    M, P0 : ndarray, shape (101, 101)
        Tables in pu of ``P_nom``; rows are GV opening, columns runner angle, both on [0, 1].
    source : str
        Where the tables came from (for error messages and run metadata).
    """

    def __init__(self, M, P0, source='<memory>'):
        M = np.asarray(M, dtype=float)
        P0 = np.asarray(P0, dtype=float)
        for name, table in (('M', M), ('P0', P0)):
            if table.shape != (GRID, GRID):
                raise ValueError(f'characteristic {source}: table {name} has shape {table.shape},'
                                 f' expected ({GRID}, {GRID})')
            if not np.all(np.isfinite(table)):
                raise ValueError(f'characteristic {source}: table {name} holds NaN or inf')
        self.M = M
        self.P0 = P0
        self.source = str(source)
        # Stacked for one gather per corner in the hot loop.
        self._tables = np.stack([M, P0], axis=-1).reshape(GRID * GRID, 2)

    def table(self, head_ratio):
        """Return ``P_ss`` on the grid for ``head_ratio = h_act/h_nom``."""
        return np.maximum(self.M * head_ratio + self.P0, 0.0)

    def power(self, gv, alpha, head_ratio):
        """
        Bilinear ``P_ss(Y, alpha)`` in pu for arrays ``gv``, ``alpha`` of shape (n,).

        ``head_ratio`` broadcasts against them.
        """
        x = np.minimum(np.maximum(gv, 0.0), 1.0) * (GRID - 1)
        y = np.minimum(np.maximum(alpha, 0.0), 1.0) * (GRID - 1)
        i = np.minimum(x.astype(np.intp), GRID - 2)
        j = np.minimum(y.astype(np.intp), GRID - 2)
        fx = (x - i)[:, None]
        fy = (y - j)[:, None]
        base = i * GRID + j
        t = self._tables
        c00 = t[base]
        c01 = t[base + 1]
        c10 = t[base + GRID]
        c11 = t[base + GRID + 1]
        top = c00 + (c01 - c00) * fy
        mp = top + (c10 + (c11 - c10) * fy - top) * fx
        return np.maximum(mp[:, 0] * head_ratio + mp[:, 1], 0.0)

    def combination_coefficients(self, head_ratio):
        """
        Fit the combination curve at ``head_ratio``: highest-power ``alpha`` per GV value,
        fifth-order polynomial (highest power first, as ``numpy.polyval``).

        GV rows where the whole row is zero (no power at any angle) carry no information and
        are left out of the fit.
        """
        table = self.table(head_ratio)
        best = AXIS[np.argmax(table, axis=1)]
        useful = table.max(axis=1) > 0.0
        if useful.sum() < 6:
            raise ValueError(f'characteristic {self.source}: fewer than 6 GV values give power;'
                             ' cannot fit a combination curve')
        return np.polyfit(AXIS[useful], best[useful], 5)

    def cam_power(self, gv, head_ratio, coefficients=None):
        """Steady-state power in pu along the combination curve, for GV opening(s) ``gv``."""
        coefficients = self.combination_coefficients(head_ratio) if coefficients is None \
            else coefficients
        gv = np.atleast_1d(np.asarray(gv, dtype=float))
        if gv.shape == (1,) and np.ndim(head_ratio) == 0:
            return np.array([self._cam_power_scalar(float(gv[0]), float(head_ratio),
                                                    coefficients)])
        return self.power(gv, cam_angle(gv, coefficients), head_ratio)

    def _cam_power_scalar(self, gv, head_ratio, coefficients):
        """``cam_power`` of one GV value in plain floats: the same IEEE operations in the same
        order as the array path (:func:`cam_angle`, then :meth:`power`'s bilinear table),
        without the numpy call overhead (capacities are computed for every run's metadata)."""
        alpha = cam_angle(gv, [float(c) for c in coefficients])
        x = min(max(gv, 0.0), 1.0) * (GRID - 1)
        y = alpha * (GRID - 1)
        i = min(int(x), GRID - 2)
        j = min(int(y), GRID - 2)
        fx, fy = x - i, y - j
        t = self._tables
        base = i * GRID + j
        out = []
        for col in (0, 1):
            c00, c01 = float(t[base, col]), float(t[base + 1, col])
            c10, c11 = float(t[base + GRID, col]), float(t[base + GRID + 1, col])
            top = c00 + (c01 - c00) * fy
            out.append(top + (c10 + (c11 - c10) * fy - top) * fx)
        return max(out[0] * head_ratio + out[1], 0.0)

    def save_npz(self, path):
        """Write the two tables to an NPZ file."""
        np.savez_compressed(path, M=self.M, P0=self.P0)


def _load_csv(path):
    text = read_text(path, f'characteristic {path}', CHARACTERISTIC_BYTES,
                     'a CSV table of numbers')
    try:
        table = np.loadtxt(io.StringIO(text), delimiter=',', comments='#', ndmin=2)
    except ValueError as exc:
        # numpy's message quotes the cell; name only where it is (the file may be anyone's)
        where = re.search(r'at row (\d+), column (\d+)', str(exc))
        at = (f' (row {int(where[1]) + 1}, column {where[2]} is not a number)' if where
              else ' (rows of equal length expected)')
        raise ValueError(f'characteristic {path}: not a table of numbers{at}') from None
    return table


def load_characteristic(path, nominal_head_m):
    """
    Load a characteristic from NPZ or CSV (see the module docstring for the formats).

    Raises ValueError naming the file, the table and what was expected when it is malformed.
    """
    path = Path(path)
    check_file(path, f'characteristic {path}', CHARACTERISTIC_BYTES, 'an .npz or .csv file')
    suffix = path.suffix.lower()
    if suffix == '.npz':
        try:
            return _load_npz(path, nominal_head_m)
        except (OSError, EOFError, zipfile.BadZipFile, zlib.error, KeyError) as exc:
            raise ValueError(f'characteristic {path}: not a readable NPZ file '
                             f'({type(exc).__name__}: {exc}); expected numpy .npz '
                             'arrays') from None
    if suffix == '.csv':
        table = _load_csv(path)
        return TurbineCharacteristic(table, np.zeros_like(table), path)
    raise ValueError(f'characteristic {path}: unknown format {suffix!r}, expected .npz or .csv')


def _load_npz(path, nominal_head_m):
    data = read_bytes(path, f'characteristic {path}', CHARACTERISTIC_BYTES, 'an .npz file')
    with np.load(io.BytesIO(data)) as npz:
        keys = set(npz.files)
        if {'M', 'P0'} <= keys:
            return TurbineCharacteristic(npz['M'], npz['P0'], path)
        if 'P_ss' in keys:
            if 'head_m' not in keys:
                raise ValueError(f'characteristic {path}: P_ss given without head_m '
                                 '(the head it was measured at)')
            head = float(npz['head_m'])
            if not head > 0:
                raise ValueError(f'characteristic {path}: head_m = {head}, expected > 0')
            # P_ss at head h: M = P_ss * h_nom / h, P0 = 0, so P_ss(h) is reproduced.
            return TurbineCharacteristic(npz['P_ss'] * nominal_head_m / head,
                                         np.zeros((GRID, GRID)), path)
        raise ValueError(f'characteristic {path}: holds {sorted(keys)}, expected M and P0, '
                         'or P_ss and head_m')
