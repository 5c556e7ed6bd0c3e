"""
A unit's characteristic from its index tests: scattered measured points (GV opening, blade
angle, power, optionally flow) at one head, smoothed onto the model's 101 x 101 grid.

The rule (docs/characteristic.md says the same for users):

* **Cam first.** A thin-plate smoothing spline through the points
  (``scipy.interpolate.RBFInterpolator``, axes in pu, smoothing weight by 5-fold
  cross-validation over ``SMOOTHING_GRID``) gives a first surface; its ridge (the best blade
  angle per GV opening, a fifth-order fit over the tested GV range, as the model's own
  combination curve) is the first estimate of the cam.
* **Smoothing.** Power is then fitted, by least squares, as a tensor polynomial in the GV
  opening (degree ``GV_DEGREES``) and the blade angle *off that cam* (degree
  ``OFF_CAM_DEGREES``), the degrees with the least 5-fold cross-validated RMS error; its ridge
  is the next cam, and the fit is repeated (``CAM_ROUNDS``). Across the cam a Kaplan's power
  is a smooth hump and along it a smooth curve, so a low-order polynomial in these coordinates
  follows the unit and averages the noise (the cross-validated error is then close to the
  noise itself, ``cv_rms_mw``).
* **Extrapolation.** GV rows below the lowest tested opening are zero (the unit is not
  characterised there; the model fits its cam over rows that give power), rows above the
  highest tested opening repeat that row. Within the tested GV range, blade angles outside
  the points take the polynomial's continuation; power is clipped to ``[0, 1.5]`` pu, flow to
  ``>= 0``. ``extrapolated_fraction`` is the share of grid nodes outside the points' hull.
* **Sparse regions.** Where the unit operates, every grid node within ``CAM_BAND`` of the
  rebuilt cam over the tested GV range, must have a measured point within ``max_gap`` (pu,
  Euclidean over GV and blade angle), and the cam itself must lie inside the points' hull. Otherwise
  :class:`SparseDataError` names the region (GV and blade ranges: the connected area about
  the worst node where the nearest point is more than half ``max_gap`` away) that is too
  sparse. The cam is what the model runs on, so no part of it may be extrapolated.

The table is ``P_ss`` in pu of the unit's rated power at the test head ``head_m``; it is saved
as an NPZ with ``P_ss`` and ``head_m`` (``load_characteristic`` reads it as
``M = P_ss h_nom / h``, ``P0 = 0``), with ``Q_ss`` (flow, the column's unit) beside it when the
points have flow. The model itself uses power only.
"""

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from .characteristic import AXIS, GRID, TurbineCharacteristic

#: Smoothing weights of the first (cam-finding) spline tried by cross-validation (the
#: ``smoothing`` of RBFInterpolator, for values in pu).
SMOOTHING_GRID = (1e-5, 1e-4, 1e-3, 1e-2, 0.1)
FOLDS = 5
#: Largest distance (pu of GV and blade angle) from a grid node inside the data's hull, or
#: from a cam point, to the nearest measured point.
MAX_GAP = 0.1
#: The most index-test points ``characteristic`` fits (docs/unit_file.md): a real campaign
#: has tens to hundreds; at this many the fit takes about 35 s and 0.3 GB on 2 cores.
MAX_POINTS = 5000
#: The operating region checked for sparse data: blade angles within this of the cam (pu).
CAM_BAND = 0.1
MIN_POINTS = 20
POWER_CEILING_PU = 1.5

#: Accepted column names (case-insensitive) and the factor to pu.
GV_COLUMNS = {'gv_pu': 1.0, 'gv': 1.0, 'gv_pct': 0.01, 'guidevane': 0.01}
BLADE_COLUMNS = {'blade_pu': 1.0, 'blade': 1.0, 'blade_pct': 0.01, 'bladeang': 0.01}
POWER_COLUMNS = ('power_mw', 'insacpow')
FLOW_COLUMNS = ('flow', 'flow_m3s')


class SparseDataError(InputError):
    """The index-test points leave a region of the operating range without data."""


@dataclass
class IndexPoints:
    """Index-test points: GV and blade angle in pu, power in MW, flow (or None)."""

    gv: np.ndarray
    blade: np.ndarray
    power_mw: np.ndarray
    flow: object = None
    source: str = '<memory>'

    def __len__(self):
        return len(self.gv)


def _pick(header, names, path, what):
    lower = {h.strip().lower(): i for i, h in enumerate(header)}
    for name in names:
        if name in lower:
            return name, lower[name]
    raise InputError(f'{path}, line 1: no {what} column; expected one of '
                     f'{", ".join(names)} (header: {", ".join(header)})')


def read_points(path):
    """:class:`IndexPoints` from a CSV with a header (see ``GV_COLUMNS`` and the others)."""
    from ..input_files import CSV_BYTES, read_text
    path = Path(path)
    text = read_text(path, str(path), CSV_BYTES, 'an index-test CSV file')
    rows = [r for r in csv.reader(line for line in text.splitlines()
                                  if line.strip() and not line.lstrip().startswith('#'))]
    if not rows:
        raise InputError(f'{path}: empty; expected a header and index-test points')
    header = rows[0]
    if len(rows) - 1 > MAX_POINTS:
        raise InputError(f'{path}: {len(rows) - 1} points; at most {MAX_POINTS} are fitted (the '
                         "thin-plate spline's memory grows with the square of the points and "
                         'its time with the cube): average neighbouring points, or keep '
                         f'one point in {math.ceil((len(rows) - 1) / MAX_POINTS)}')
    gv_name, gv_i = _pick(header, list(GV_COLUMNS), path, 'GV opening')
    bl_name, bl_i = _pick(header, list(BLADE_COLUMNS), path, 'blade angle')
    _p, p_i = _pick(header, POWER_COLUMNS, path, 'power')
    try:
        _f, f_i = _pick(header, FLOW_COLUMNS, path, 'flow')
    except InputError:
        f_i = None
    columns = {gv_i: [], bl_i: [], p_i: []}
    if f_i is not None:
        columns[f_i] = []
    for n, row in enumerate(rows[1:], start=2):
        for i in columns:
            try:
                value = float(row[i])
            except (IndexError, ValueError):
                raise InputError(f'{path}, line {n}, column {header[i].strip()}: '
                                 f'{row[i] if i < len(row) else "missing"!r} is not a number; '
                                 'expected a value in every row') from None
            if not math.isfinite(value):
                raise InputError(f'{path}, line {n}, column {header[i].strip()}: {value} '
                                 'is not a finite number')
            columns[i].append(value)
    gv = np.array(columns[gv_i]) * GV_COLUMNS[gv_name]
    blade = np.array(columns[bl_i]) * BLADE_COLUMNS[bl_name]
    for name, values in ((header[gv_i].strip(), gv), (header[bl_i].strip(), blade)):
        bad = (values < -1e-9) | (values > 1 + 1e-9)
        if bad.any():
            i = int(np.argmax(bad))
            raise InputError(f'{path}, line {i + 2}, column {name}: {values[i]:g} pu is '
                             'outside the travel; expected 0 to 1 pu (0 to 100 %)')
    flow = np.array(columns[f_i]) if f_i is not None else None
    return IndexPoints(gv, blade, np.array(columns[p_i]), flow, str(path))


def write_points(path, gv, blade, power_mw, comment=''):
    """Index tests as the CSV ``read_points`` reads: ``gv_pct,blade_pct,power_mw`` (GV and
    blade in %), after a ``# comment`` line when one is given; returns ``path``."""
    rows = '\n'.join(f'{g * 100:.3f},{b * 100:.3f},{p:.3f}'
                     for g, b, p in zip(gv, blade, power_mw))
    head = f'# {comment}\n' if comment else ''
    Path(path).write_text(head + 'gv_pct,blade_pct,power_mw\n' + rows + '\n')
    return path


def _spline(x, y, smoothing):
    from scipy.interpolate import RBFInterpolator
    return RBFInterpolator(x, y, kernel='thin_plate_spline', smoothing=smoothing)


def choose_smoothing(x, y, seed=0):
    """``(smoothing, cv_rms)``: the ``SMOOTHING_GRID`` weight with the least 5-fold CV RMS."""
    rng = np.random.default_rng(seed)
    folds = rng.permutation(len(y)) % FOLDS
    scores = []
    for s in SMOOTHING_GRID:
        errors = []
        for k in range(FOLDS):
            train, test = folds != k, folds == k
            try:
                errors.append(_spline(x[train], y[train], s)(x[test]) - y[test])
            except np.linalg.LinAlgError:
                errors = None
                break
        scores.append(math.inf if errors is None else
                      float(np.sqrt(np.mean(np.concatenate(errors) ** 2))))
    best = int(np.argmin(scores))
    return SMOOTHING_GRID[best], scores[best], dict(zip(SMOOTHING_GRID, scores))


#: Degrees tried by cross-validation: in GV, and in the blade angle off the cam.
GV_DEGREES = (3, 4, 5, 6)
OFF_CAM_DEGREES = (2, 3, 4)
CAM_ROUNDS = 2


class _Poly:
    """Least-squares tensor polynomial ``sum a_ij g^i d^j`` (g centred on 0.5)."""

    def __init__(self, u, y, degrees):
        self.degrees = degrees
        self.coef = np.linalg.lstsq(self.design(u), y, rcond=None)[0]

    def design(self, u):
        g, d = u[:, 0] - 0.5, u[:, 1]
        ng, nd = self.degrees
        return np.column_stack([g ** i * d ** j for i in range(ng + 1) for j in range(nd + 1)])

    def __call__(self, u):
        return self.design(u) @ self.coef


def choose_degrees(u, y, seed=0):
    """``((GV degree, off-cam degree), cv_rms, scores)`` with the least 5-fold CV RMS."""
    rng = np.random.default_rng(seed)
    folds = rng.permutation(len(y)) % FOLDS
    scores = {}
    for ng in GV_DEGREES:
        for nd in OFF_CAM_DEGREES:
            if (ng + 1) * (nd + 1) >= 0.5 * len(y):
                continue
            errors = [_Poly(u[folds != k], y[folds != k], (ng, nd))(u[folds == k])
                      - y[folds == k] for k in range(FOLDS)]
            scores[(ng, nd)] = float(np.sqrt(np.mean(np.concatenate(errors) ** 2)))
    if not scores:
        raise InputError(f'{len(y)} points are too few for the smallest polynomial; expected '
                         f'at least {2 * (GV_DEGREES[0] + 1) * (OFF_CAM_DEGREES[0] + 1)}')
    best = min(scores, key=scores.get)
    return best, scores[best], scores


def _region(hole, worst):
    """'GV a-b pu, blade c-d pu': the connected part of ``hole`` (101 x 101) holding the grid
    node ``worst`` (row, column)."""
    from scipy import ndimage
    labels, _n = ndimage.label(hole)
    rows, cols = np.nonzero(labels == labels[worst])
    return (f'GV {AXIS[rows.min()]:.2f}-{AXIS[rows.max()]:.2f} pu, blade angle '
            f'{AXIS[cols.min()]:.2f}-{AXIS[cols.max()]:.2f} pu')


def _gv_edges(table, points):
    """Rows below the lowest tested GV opening are zero; rows above the highest hold it."""
    table = table.copy()
    below = AXIS < points.gv.min() - 1e-9
    above = AXIS > points.gv.max() + 1e-9
    table[below] = 0.0
    if above.any():
        table[above] = table[np.flatnonzero(~above)[-1]]
    return table


def _ridge(table, points):
    """Fifth-order fit of the best blade angle per GV over the tested GV range."""
    rows = (AXIS >= points.gv.min()) & (AXIS <= points.gv.max()) & (table.max(axis=1) > 0)
    if rows.sum() < 6:
        raise InputError(f'{points.source}: power at fewer than 6 GV grid values; expected '
                         'index tests over a range of GV openings')
    return np.polyfit(AXIS[rows], AXIS[np.argmax(table[rows], axis=1)], 5)


def build(points, rated_power_mw, head_m, max_gap=MAX_GAP):
    """
    Rebuild the characteristic; returns a dict with ``characteristic``
    (:class:`TurbineCharacteristic` at ``head_m`` taken as nominal: ``M = P_ss``, ``P0 = 0``),
    ``P_ss`` and ``Q_ss`` (grids), the fitted values and residuals at the points, the smoothing
    and the coverage figures. Raises :class:`SparseDataError` (see the module docstring).
    """
    from scipy.spatial import Delaunay, cKDTree
    if len(points) < MIN_POINTS:
        raise InputError(f'{points.source}: {len(points)} points; expected at least '
                         f'{MIN_POINTS} index-test points')
    x = np.column_stack([points.gv, points.blade])
    if len(np.unique(x, axis=0)) < len(x):
        raise InputError(f'{points.source}: a (GV, blade) setting is given twice; expected '
                         'one row per setting (average repeated readings)')
    p_pu = points.power_mw / rated_power_mw
    gg, bb = np.meshgrid(AXIS, AXIS, indexing='ij')
    nodes = np.column_stack([gg.ravel(), bb.ravel()])
    # Stage 1: the spline over (GV, blade) and its ridge, the first estimate of the cam.
    smoothing, _cv, _scores = choose_smoothing(x, p_pu)
    first = np.clip(_spline(x, p_pu, smoothing)(nodes).reshape(GRID, GRID), 0.0,
                    POWER_CEILING_PU)
    cam = _ridge(first, points)
    # Stage 2: a polynomial in GV and the angle off that cam (degrees by cross-validation),
    # its ridge the next cam; twice.
    for _round in range(CAM_ROUNDS):
        u = np.column_stack([x[:, 0], x[:, 1] - np.polyval(cam, x[:, 0])])
        degrees, cv_rms, cv_scores = choose_degrees(u, p_pu)
        surface = _Poly(u, p_pu, degrees)
        mapped = np.column_stack([nodes[:, 0], nodes[:, 1] - np.polyval(cam, nodes[:, 0])])
        table = _gv_edges(np.clip(surface(mapped).reshape(GRID, GRID), 0.0,
                                  POWER_CEILING_PU), points)
        used_cam = cam
        cam = _ridge(table, points)
    cam = used_cam
    hull = Delaunay(x)
    inside = (hull.find_simplex(nodes) >= 0).reshape(GRID, GRID)
    gap = cKDTree(x).query(nodes)[0].reshape(GRID, GRID)
    tested = (AXIS >= points.gv.min()) & (AXIS <= points.gv.max())
    near_cam = np.abs(bb - np.polyval(cam, gg)) <= CAM_BAND
    sparse = tested[:, None] & near_cam & (gap > max_gap)
    if sparse.any():
        # Name the hole: the connected area about the worst node where the nearest point is
        # more than half the allowed gap away.
        worst = np.unravel_index(np.argmax(np.where(sparse, gap, -1.0)), gap.shape)
        hole = tested[:, None] & near_cam & (gap > 0.5 * max_gap)
        raise SparseDataError(
            f'{points.source}: too few index-test points in {_region(hole, worst)}: a grid '
            f'node there is {gap[worst]:.3f} pu from the nearest point; expected at most '
            f'{max_gap:g} (--max-gap); add points there')
    # The cam over the tested GV range must be covered by data.
    char = TurbineCharacteristic(table, np.zeros_like(table), points.source)
    rows = (AXIS >= points.gv.min()) & (AXIS <= points.gv.max())
    best_alpha = AXIS[np.argmax(table, axis=1)]
    useful = rows & (table.max(axis=1) > 0)
    cam_nodes = np.column_stack([AXIS[useful], best_alpha[useful]])
    cam_gap = cKDTree(x).query(cam_nodes)[0] if len(cam_nodes) else np.zeros(0)
    cam_out = (hull.find_simplex(cam_nodes) < 0) | (cam_gap > max_gap) if len(cam_nodes) \
        else np.zeros(0, bool)
    if cam_out.any():
        g = cam_nodes[cam_out, 0]
        a = cam_nodes[cam_out, 1]
        raise SparseDataError(
            f'{points.source}: the combination curve (best blade angle) at GV '
            f'{g.min():.2f}-{g.max():.2f} pu, blade angle {a.min():.2f}-{a.max():.2f} pu has '
            f'no index-test point within {max_gap:g} pu (or lies outside the tested settings);'
            ' add points along the cam there')
    fitted = surface(np.column_stack([x[:, 0], x[:, 1] - np.polyval(cam, x[:, 0])]))
    flow_table = flow_fit = None
    if points.flow is not None:
        u = np.column_stack([x[:, 0], x[:, 1] - np.polyval(cam, x[:, 0])])
        flow_degrees, _cv, _scores = choose_degrees(u, points.flow)
        flow_surface = _Poly(u, points.flow, flow_degrees)
        flow_table = _gv_edges(np.maximum(flow_surface(mapped).reshape(GRID, GRID), 0.0),
                               points)
        flow_fit = flow_surface(u)
    residual_mw = (p_pu - fitted) * rated_power_mw
    return {'characteristic': char, 'P_ss': table, 'Q_ss': flow_table, 'head_m': float(head_m),
            'fitted_mw': fitted * rated_power_mw, 'residual_mw': residual_mw,
            'flow_fitted': flow_fit, 'smoothing': smoothing, 'degrees': list(degrees),
            'cam': [float(c) for c in cam], 'cv_rms_mw': cv_rms * rated_power_mw,
            'cv_scores_mw': {f'{k[0]},{k[1]}': v * rated_power_mw
                             for k, v in cv_scores.items()},
            'rms_residual_mw': float(np.sqrt(np.mean(residual_mw ** 2))),
            'extrapolated_fraction': float(1.0 - inside.mean()),
            'max_gap_inside_pu': float(gap[inside].max()), 'max_gap': max_gap,
            'points': len(points), 'cam_gv_range': [float(points.gv.min()),
                                                     float(points.gv.max())]}


def save(result, path):
    """Write the NPZ (``P_ss``, ``head_m``, and ``Q_ss`` when there is flow)."""
    arrays = {'P_ss': result['P_ss'], 'head_m': np.array(result['head_m'])}
    if result['Q_ss'] is not None:
        arrays['Q_ss'] = result['Q_ss']
    np.savez_compressed(path, **arrays)


def plot(result, points, path):
    """Rebuilt power map with the points, and the residuals against GV and blade angle."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.4))
    ax = axes[0]
    levels = np.linspace(0, max(float(result['P_ss'].max()), 1e-3), 16)
    cs = ax.contourf(AXIS, AXIS, result['P_ss'].T, levels=levels, cmap='viridis')
    fig.colorbar(cs, ax=ax, label='P_ss (pu of rated)')
    ax.scatter(points.gv, points.blade, s=6, c='w', edgecolors='k', linewidths=0.3,
               label='index-test points')
    best = AXIS[np.argmax(result['P_ss'], axis=1)]
    rows = result['P_ss'].max(axis=1) > 0
    ax.plot(AXIS[rows], best[rows], 'r-', lw=1, label='best blade angle (cam)')
    ax.set_xlabel('GV opening (pu)')
    ax.set_ylabel('blade angle (pu)')
    ax.legend(fontsize=7, loc='lower right')
    ax.set_title(f'rebuilt characteristic at {result["head_m"]:g} m', fontsize=9)
    for ax, values, label in ((axes[1], points.gv, 'GV opening (pu)'),
                              (axes[2], points.blade, 'blade angle (pu)')):
        ax.plot(values, result['residual_mw'], '.', ms=3)
        ax.axhline(0, color='0.5', lw=0.8)
        ax.set_xlabel(label)
        ax.set_ylabel('measured - fitted power (MW)')
        ax.set_title(f'residuals: rms {result["rms_residual_mw"]:.3f} MW, CV rms '
                     f'{result["cv_rms_mw"]:.3f} MW', fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
