"""
Analyses of a study table (one row per parameter set): heat maps of the margins over a grid,
standardized regression coefficients over a sample, and pass probabilities with a confidence
interval.

A table is a list of rows (dicts, column name -> value), as :func:`read_table` returns from
``table.csv`` (by the one cell rule of :func:`parse_cell`: blank None, ``True``/``False``
bool, numbers float, text text) or the study engine
(:func:`kaplan_fcr_ros.study.evaluate.evaluate_sets`) returns directly. Columns are told
apart by name (:func:`classify`). Nothing here imports rclpy.
"""

import csv
import io
import math
import re
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..input_files import RESULTS_BYTES, read_text
from ..unit_config import field

#: Two-sided 95 % normal quantile, for the Wilson interval (Wilson 1927; Agresti & Coull 1998).
Z_95 = 1.959963984540054
#: Column of the smallest margin of a set over its requirements' margins.
MIN_MARGIN = 'min_margin'
#: Column telling whether a set passed every requirement.
ALL_PASSED = 'passed'
#: A requirement's verdict in a test: ``LABEL.R8.passed``, ``LABEL.R1b.passed``,
#: ``LABEL.drop-back.passed``.
REQUIREMENT_PASS = re.compile(r'\.(R[0-9][0-9A-Za-z]*|drop-back)\.passed$')
#: Columns that are neither parameters nor outputs.
NOT_OUTPUTS = ('set', 'min_margin_at')


# ---------------------------------------------------------------------------------- the table

#: The column of the set index (read as an int).
SET = 'set'


def parse_cell(text, kind=None):
    """
    A table cell back to its value, by the one rule of study tables (``table.csv``, chunk
    files) for every reader:

    * blank (empty or only spaces) -> None, and so is ``nan`` (no value);
    * ``kind is str`` (a text column such as ``governor.feedback``) -> the text as written
      (a unit named ``True`` or ``1`` stays text);
    * ``True`` / ``False`` (any case, as a spreadsheet may write them) -> bool;
    * a number -> float (``kind is int``, the ``set`` column: int); ``inf`` stays infinite;
    * anything else -> the text as written.

    Parameters
    ----------
    text : str or None
        The cell (None for a cell missing from its row).
    kind : type, optional
        ``str`` or ``int`` for a column known to hold text or whole numbers.
    """
    if text is None or text.strip() == '':
        return None
    if kind is str:
        return text
    word = text.strip()
    if word.lower() in ('true', 'false'):
        return word.lower() == 'true'
    try:
        number = int(word) if kind is int else float(word)
    except ValueError:
        return text
    return None if number != number else number


def column_kinds(header):
    """The ``kind`` of :func:`parse_cell` of each column of ``header`` that has one: ``set``
    int, a text unit parameter str."""
    kinds = {SET: int}
    for name in header:
        try:
            if field(name).kind is str:
                kinds[name] = str
        except ValueError:
            pass  # not a parameter column
    return kinds


def read_table(path):
    """
    Rows of a study ``table.csv`` (or a chunk file) as dicts of values, cells by
    :func:`parse_cell` (``set`` an int, text parameters text, blanks None; a cell missing
    from its row None). InputError if the table has no rows.
    """
    path = Path(path)
    # Through the input-file rules (a regular file, the results size limit, UTF-8): a table is
    # a file a user names too.
    text = read_text(path, f'study table {path}', RESULTS_BYTES, 'a study table.csv')
    reader = csv.reader(io.StringIO(text, newline=''))
    header = next(reader, None) or []
    kinds = column_kinds(header)
    rows = [{c: parse_cell(row[k] if k < len(row) else None, kinds.get(c))
             for k, c in enumerate(header)} for row in reader]
    if not rows:
        raise InputError(f'study table {path}: no rows, expected one per parameter set')
    return rows


def write_csv(path, rows, columns=None):
    """Write ``rows`` (dicts) to ``path`` with a header of ``columns`` (default: all keys)."""
    columns = columns or list(dict.fromkeys(k for row in rows for k in row))
    path = Path(path)
    with path.open('w', newline='', encoding='utf-8') as handle:
        writer = csv.DictWriter(handle, columns, extrasaction='ignore')
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _cell(row.get(k)) for k in columns})
    return path


def _cell(value):
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ''
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    return value


def is_parameter(name):
    """True when ``name`` is a dotted unit key (a parameter of the study)."""
    try:
        field(name)
    except ValueError:
        return False
    return True


def classify(rows):
    """
    Sort a table's columns (the study engine's names, kaplan_fcr_ros.study.evaluate): a dict
    of lists of column names in table order.

    ``parameters``: dotted unit keys. ``margins``: ``LABEL.QUANTITY.margin``, the results'
    normalised signed margins (positive passes). ``passes``: a requirement's verdict per test,
    ``LABEL.R8.passed`` (``drop-back`` unnumbered; True / False, blank where not evaluated).
    ``tests``: ``LABEL.passed``. ``products``: ``PRODUCT.prequalified``. ``quantities``: every
    other column holding numbers (values, reduction factors, capacities), except ``set``.
    ``min_margin`` and ``passed`` (every requirement of the set) are the set's summary.
    """
    columns = list(dict.fromkeys(k for row in rows for k in row))
    out = {'parameters': [], 'margins': [], 'passes': [], 'tests': [], 'products': [],
           'quantities': []}
    for name in columns:
        if is_parameter(name):
            out['parameters'].append(name)
        elif name in (MIN_MARGIN, ALL_PASSED) or name in NOT_OUTPUTS or \
                name.endswith('evaluable'):
            continue
        elif REQUIREMENT_PASS.search(name):
            out['passes'].append(name)
        elif name.endswith('.prequalified'):
            out['products'].append(name)
        elif name.endswith('.passed'):
            out['tests'].append(name)
        elif name.endswith('.margin'):
            out['margins'].append(name)
        elif any(_is_number(row.get(name)) for row in rows):
            out['quantities'].append(name)
    return out


def _is_number(value):
    return isinstance(value, (int, float, np.integer, np.floating)) and \
        not isinstance(value, bool) and math.isfinite(float(value))


def column(rows, name):
    """A column as a float array (True/False as 1/0; NaN where blank, text or missing)."""
    return np.array([float(row[name]) if _is_number(row.get(name)) or
                     isinstance(row.get(name), bool) else math.nan for row in rows],
                    dtype=float)


def with_summary_columns(rows):
    """
    Rows with ``min_margin`` (the smallest margin of the set) and ``passed`` (every
    requirement of the set passed), computed from the margin and pass columns where the
    table does not have them already.
    """
    kinds = classify(rows)
    out = []
    for row in rows:
        extra = {}
        if not _is_number(row.get(MIN_MARGIN)):
            values = [row.get(m) for m in kinds['margins']]
            extra[MIN_MARGIN] = (min(float(v) for v in values)
                                 if values and all(map(_is_number, values)) else math.nan)
        if not isinstance(row.get(ALL_PASSED), bool):
            flags = [row.get(p) for p in kinds['passes']]
            extra[ALL_PASSED] = bool(flags) and all(f is True for f in flags)
        out.append(dict(row, **extra))
    return out


# ------------------------------------------------------- standardized regression coefficients

def standardized_regression(x, y):
    """
    Standardized regression coefficients of ``y`` on the columns of ``x``, and R^2.

    Parameters
    ----------
    x : array (n, p)
        Parameter values, one row per set.
    y : array (n,)
        One output.

    Returns
    -------
    src : array (p,)
        ``b_j sd(x_j) / sd(y)`` with ``b`` the least-squares coefficients of
        ``y = b_0 + sum_j b_j x_j``; NaN for a constant parameter.
    r2 : float
        ``1 - SS_res / SS_tot`` of that fit (NaN when ``y`` is constant).

    Notes
    -----
    The SRC measure how much of the output's spread each parameter explains when the output
    is close to linear in the parameters (Saltelli et al., *Global Sensitivity Analysis: The
    Primer*, 2008, sec. 1.2.5); ``sum_j src_j^2 = R^2`` for uncorrelated parameters. With
    R^2 well below 1 the output is not linear in them and the SRC say less.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.ndim != 2 or y.shape != (x.shape[0],):
        raise ValueError(f'standardized_regression: x {x.shape} and y {y.shape}, expected '
                         '(n, p) and (n,)')
    src = np.full(x.shape[1], math.nan)
    sy = y.std(ddof=1) if len(y) > 1 else 0.0
    sx = x.std(axis=0, ddof=1) if len(y) > 1 else np.zeros(x.shape[1])
    varying = sx > 0
    if not sy > 0 or not varying.any() or len(y) <= varying.sum() + 1:
        return src, math.nan
    zx = (x[:, varying] - x[:, varying].mean(axis=0)) / sx[varying]
    zy = (y - y.mean()) / sy
    beta, *_ = np.linalg.lstsq(zx, zy, rcond=None)
    residual = zy - zx @ beta
    src[varying] = beta
    return src, float(1.0 - residual @ residual / (zy @ zy))


def sensitivity(rows, parameters=None, outputs=None):
    """
    SRC of every output on every parameter: rows ``{output, parameter, src, r2, n}``.

    Outputs default to the margins and quantities of the table; sets where an output is not
    a number (not evaluable) are left out of that output's fit (``n`` says how many were
    used). Outputs that do not vary are skipped.
    """
    kinds = classify(rows)
    parameters = kinds['parameters'] if parameters is None else parameters
    if outputs is None:
        outputs = [MIN_MARGIN] if any(MIN_MARGIN in row for row in rows) else []
        outputs += kinds['margins'] + kinds['quantities']
    x = np.column_stack([column(rows, p) for p in parameters]) if parameters else None
    out = []
    if x is None:
        return out
    for name in outputs:
        y = column(rows, name)
        keep = np.isfinite(y) & np.all(np.isfinite(x), axis=1)
        if keep.sum() < 3 or not np.ptp(y[keep]) > 0:
            continue
        src, r2 = standardized_regression(x[keep], y[keep])
        for p, value in zip(parameters, src):
            out.append({'output': name, 'parameter': p, 'src': float(value), 'r2': r2,
                        'n': int(keep.sum())})
    return out


# --------------------------------------------------------------------------- pass probability

def wilson_interval(passed, n, z=Z_95):
    """
    The Wilson score interval of a pass probability: ``(p_hat, low, high)``.

    ``low, high = (p + z^2/2n -/+ z sqrt(p (1-p)/n + z^2/4n^2)) / (1 + z^2/n)`` with
    ``p = passed / n`` (E. B. Wilson, J. Am. Stat. Assoc. 22, 1927). Unlike the normal
    approximation it stays inside [0, 1] and is not empty at 0 or n passes.
    """
    if n <= 0 or not 0 <= passed <= n:
        raise ValueError(f'wilson_interval: {passed} passes of {n} sets, expected 0 <= passes '
                         '<= n and n > 0')
    p = passed / n
    z2 = z * z
    centre = p + z2 / (2 * n)
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    scale = 1 + z2 / n
    return p, max(0.0, (centre - half) / scale), min(1.0, (centre + half) / scale)


def products_of(name):
    """
    The products a column counts for, from its test label: ``('fcr-n',)``,
    ``('fcr-d-up',)``...; an FCR-D sine set counts for both FCR-D products (as
    ``prequal.programme.summarise`` counts it); ``()`` for a column of no test.
    """
    head = name.split('.', 1)[0]
    if head.startswith('fcr-d') and '-sine' in head:
        return ('fcr-d-up', 'fcr-d-down')
    for product in ('fcr-d-up', 'fcr-d-down', 'fcr-n'):
        if head.startswith(product):
            return (product,)
    return ()


def pass_probability(rows, z=Z_95):
    """
    Pass probability with a Wilson interval (95 % by default): of each requirement in each
    test (``LABEL.R8.passed``), of each product (every requirement of its tests passed:
    ``fcr-n``; prequalified: ``fcr-n.prequalified``, which a reduction factor may still
    grant) and of all requirements together (``passed``).

    Returns rows ``{what, passed, n, probability, low, high}``. A set where a requirement was
    not evaluated (blank) counts as not passed: a study cannot claim what it did not check.
    """
    kinds = classify(rows)
    passes = kinds['passes']
    n = len(rows)
    if not n or not passes:
        return []
    flag = {c: np.array([row.get(c) is True for row in rows])
            for c in passes + kinds['products']}
    out = []

    def add(what, mask):
        k = int(np.count_nonzero(mask))
        p, low, high = wilson_interval(k, n, z)
        out.append({'what': what, 'passed': k, 'n': n, 'probability': p, 'low': low,
                    'high': high})

    for name in passes:
        add(name, flag[name])
    for product in ('fcr-n', 'fcr-d-up', 'fcr-d-down'):
        names = [c for c in passes if product in products_of(c)]
        if names:
            add(product, np.all([flag[c] for c in names], axis=0))
        if f'{product}.prequalified' in flag:
            add(f'{product}.prequalified', flag[f'{product}.prequalified'])
    if any(isinstance(row.get(ALL_PASSED), bool) for row in rows):
        add('all', np.array([row.get(ALL_PASSED) is True for row in rows]))
    else:
        add('all', np.all([flag[c] for c in passes], axis=0))
    return out


# -------------------------------------------------------------------------------- grid maps

def grid_axes(rows, parameters=None):
    """
    The parameters that span a grid, in table order: each takes several values and every
    combination of their values occurs exactly once. Empty when the rows are no full grid.
    """
    parameters = classify(rows)['parameters'] if parameters is None else parameters
    axes = [p for p in parameters if len(set(column(rows, p))) > 1]
    if not axes:
        return []
    counts = [len(set(column(rows, p))) for p in axes]
    combos = {tuple(row.get(p) for p in axes) for row in rows}
    return axes if math.prod(counts) == len(rows) == len(combos) else []


def grid_matrix(rows, x_key, y_key, name, reduce=np.nanmin):
    """
    ``(xs, ys, z)``: the sorted values of two grid axes and the column ``name`` on them
    (``z[i, j]`` at ``ys[i]``, ``xs[j]``). Other axes, if any, are reduced by ``reduce``
    (default the smallest: the worst case over them).
    """
    xv, yv, zv = column(rows, x_key), column(rows, y_key), column(rows, name)
    xs, ys = np.unique(xv), np.unique(yv)
    z = np.full((len(ys), len(xs)), math.nan)
    cells = {}
    for x, y, v in zip(xv, yv, zv):
        cells.setdefault((np.searchsorted(ys, y), np.searchsorted(xs, x)), []).append(v)
    for (i, j), values in cells.items():
        values = np.array(values)
        if np.isfinite(values).any():
            z[i, j] = reduce(values)
    return xs, ys, z


def heat_map(rows, x_key, y_key, name, passed=None, title=None):
    """
    A heat map (matplotlib Figure, Agg) of column ``name`` over two grid axes: diverging
    colours centred on 0, the contour ``margin = 0`` drawn black (the pass region's border),
    and, with ``passed`` (a pass column), a dot on every set whose requirement passed.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.colors import TwoSlopeNorm

    xs, ys, z = grid_matrix(rows, x_key, y_key, name)
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    finite = z[np.isfinite(z)]
    if finite.size:
        low, high = float(finite.min()), float(finite.max())
        span = max(abs(low), abs(high), 1e-12)
        norm = TwoSlopeNorm(0.0, min(low, -1e-3 * span), max(high, 1e-3 * span))
        mesh = ax.pcolormesh(xs, ys, np.ma.masked_invalid(z), cmap='RdYlGn', norm=norm,
                             shading='nearest')
        fig.colorbar(mesh, ax=ax, label=name)
        if len(xs) > 1 and len(ys) > 1 and low < 0 < high:
            contour = ax.contour(xs, ys, np.ma.masked_invalid(z), levels=[0.0], colors='k',
                                 linewidths=1.5)
            ax.clabel(contour, fmt={0.0: 'margin 0'}, fontsize=8)
    if passed is not None:
        _, _, ok = grid_matrix(rows, x_key, y_key, passed,
                               reduce=lambda v: float(np.all(v > 0.5)))
        yy, xx = np.nonzero(ok > 0.5)
        ax.plot(xs[xx], ys[yy], 'k.', ms=3, label='passes')
        if len(xx):
            ax.legend(loc='upper right', fontsize=8, framealpha=0.7)
    ax.set_xlabel(x_key)
    ax.set_ylabel(y_key)
    ax.set_title(title or name, fontsize=10)
    fig.tight_layout()
    return fig


def pass_column_for(margin, passes):
    """
    The pass column of a margin column when its name tells the requirement
    (``LABEL.R8.QUANTITY.margin`` -> ``LABEL.R8.passed``), else None.
    """
    match = re.search(r'^(.*)\.(R[0-9][0-9A-Za-z]*|drop-back)\.[^.]*\.margin$', margin)
    if match:
        name = f'{match.group(1)}.{match.group(2)}.passed'
        return name if name in passes else None
    return None


def grid_maps(rows, out_dir, axes=None):
    """
    Heat maps of every margin column (and of ``min_margin``) over the first two grid axes,
    written as PNGs to ``out_dir``; returns ``[(column, path)]``. Further axes are reduced to
    their worst case (the smallest margin). Fewer than two axes: no maps.
    """
    from matplotlib import pyplot as plt

    rows = with_summary_columns(rows)
    kinds = classify(rows)
    axes = grid_axes(rows) if axes is None else axes
    if len(axes) < 2:
        return []
    x_key, y_key = axes[1], axes[0]
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    extra = f' (worst over {", ".join(axes[2:])})' if len(axes) > 2 else ''
    written = []
    for name in kinds['margins'] + [MIN_MARGIN]:
        if not np.isfinite(column(rows, name)).any():
            continue
        passed = ALL_PASSED if name == MIN_MARGIN else pass_column_for(name, kinds['passes'])
        fig = heat_map(rows, x_key, y_key, name, passed, title=name + extra)
        path = out_dir / f'map_{_file_stem(name)}.png'
        fig.savefig(path, dpi=90)
        plt.close(fig)
        written.append((name, path))
    return written


def _file_stem(name):
    return ''.join(c if c.isalnum() or c in '-_' else '_' for c in name)[:120]


def sensitivity_map(records, path, limit=40):
    """The SRC matrix (outputs x parameters) as a figure written to ``path``; None if empty."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    outputs = list(dict.fromkeys(r['output'] for r in records))[:limit]
    parameters = list(dict.fromkeys(r['parameter'] for r in records))
    if not outputs or not parameters:
        return None
    m = np.full((len(outputs), len(parameters)), math.nan)
    r2 = {}
    for r in records:
        if r['output'] in outputs:
            m[outputs.index(r['output']), parameters.index(r['parameter'])] = r['src']
            r2[r['output']] = r['r2']
    fig, ax = plt.subplots(figsize=(2.0 + 0.6 * len(parameters), 1.2 + 0.3 * len(outputs)))
    ax.imshow(np.ma.masked_invalid(m), cmap='coolwarm', vmin=-1, vmax=1, aspect='auto')
    for i in range(len(outputs)):
        for j in range(len(parameters)):
            if np.isfinite(m[i, j]):
                ax.text(j, i, f'{m[i, j]:.2f}', ha='center', va='center', fontsize=6)
    ax.set_xticks(range(len(parameters)), parameters, rotation=70, ha='right', fontsize=7)
    ax.set_yticks(range(len(outputs)), [f'{o}  (R2 {r2[o]:.2f})' for o in outputs],
                  fontsize=7)
    ax.set_title('standardized regression coefficients', fontsize=9)
    fig.savefig(path, dpi=90, bbox_inches='tight')
    plt.close(fig)
    return Path(path)
