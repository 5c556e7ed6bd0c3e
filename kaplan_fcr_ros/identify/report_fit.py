"""
Fit a unit to a test report (``kaplan-fcr identify --report FILE``): the measured requirement
quantities per test instead of raw logs. The tests of the report are simulated at their
operating points (every parameter set a lane of one batched simulation), scored by the
results core (:func:`~kaplan_fcr_ros.core.document.score_recordings`, the scoring of every
other workflow) and the parameters fitted so that the simulated quantities reproduce the
measured ones, each weighted by its measurement uncertainty.

The report (:func:`load_report`):

* a results JSON of this tool (``prequal``'s ``results.json``, ``score --json``): per step and
  ramp test the rows ``dP_ss*``, ``dP_7.5s``, ``E_7.5s``, ``E_overshoot``; per sine set each
  period's normalised gain and phase (``sine``); the operating point from the test's
  ``operating_point``;
* or a CSV table with a header ``test, load_gv, droop, fcr_n_droop, period_s, quantity, value,
  uncertainty`` (``fcr_n_droop``, ``period_s`` and ``uncertainty`` may be blank; a sine row's
  ``quantity`` is ``gain`` or ``phase_deg``, its ``test`` the set, e.g. ``fcr-n-sine``).

Uncertainty of a quantity without one (``DEFAULT_UNCERTAINTY``): power 1 % or 0.05 MW,
energy 2 % or 0.5 MWs (the larger), normalised gain 2 % or 0.002, phase 2 degrees.

The same honesty as for logs (:mod:`.fit`): the model explains the report when every quantity
is within 3 uncertainties and the chi-square of all of them has a p-value of at least 0.001;
otherwise no parameter is determined and ``model_check`` names the tests and quantities that
misfit. Intervals are profile intervals (``Delta chi^2 <= 9``, the uncertainties taken as
stated); a parameter is determined when its profile is bounded within the search range and
within the tolerance. A report has no positions, so a rate limit is judged by its profile
alone (a limit the tests never reach has a flat profile above some value: undetermined).
"""

import csv
import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np
from scipy.stats import chi2

from ..core.document import score_recordings
from ..core.recording import Recording
from ..errors import InputError
from ..kinds import kind_of, names_a_set
from ..prequal.programme import build_requests, check_entries
from ..signals.catalog import parse_test
from ..sim.runner import simulate_batched
from ..sim.spec import droop_key, product_droop
from .fit import DT, Z_CI, _solve, covariance, global_start, is_quantised, profile
from ..signals.editions import DEFAULT_EDITION

#: Step and ramp quantities fitted (row ``quantity`` names; ``dP_ss`` also matches its
#: ``_up`` / ``_down`` / ``_rampN`` forms).
ROW_QUANTITIES = ('dP_ss', 'dP_7.5s', 'E_7.5s', 'E_overshoot')
#: (relative, absolute) uncertainty by unit; phase in degrees.
DEFAULT_UNCERTAINTY = {'MW': (0.01, 0.05), 'MWs': (0.02, 0.5), 'gain': (0.02, 0.002),
                       'phase_deg': (0.0, 2.0)}
Z_MAX = 3.0
#: The columns a CSV report may have (its quantities: ROW_QUANTITIES, sine gain and phase).
REPORT_COLUMNS = ('test', 'load_gv', 'droop', 'fcr_n_droop', 'period_s', 'quantity', 'value',
                  'uncertainty')
#: The most runs (tests, each sine period one) one report is fitted on.
MAX_REPORT_RUNS = 64
CHI2_P_MIN = 1e-3


def _fitted_row(quantity):
    return quantity in ROW_QUANTITIES or quantity.startswith('dP_ss')


def default_uncertainty(kind, value):
    rel, absolute = DEFAULT_UNCERTAINTY[kind]
    return max(rel * abs(value), absolute)


def _droops(product, op):
    """``(droop, fcr_n_droop)`` of a programme entry for a test of ``product`` at the
    recorded operating point ``op``: the droop under test by the one rule
    (:func:`~kaplan_fcr_ros.sim.spec.product_droop`), and for FCR-D the FCR-N droop beside it
    (a combination test's), None when there is none."""
    droop = product_droop(product, op)
    if droop_key(product) == 'fcr_n_droop':
        return droop, None
    return droop, op.get('fcr_n_droop') or None


def test_quantities(test):
    """``{(quantity, period or None): (value, unit)}`` of one test dict (a results JSON's)."""
    out = {}
    for row in test.get('results') or []:
        q, v = str(row.get('quantity', '')), row.get('value')
        if _fitted_row(q) and isinstance(v, (int, float)) and math.isfinite(v):
            out[(q, None)] = (float(v), row.get('unit') or 'MW')
    for period in test.get('sine') or []:
        p = float(period['period_s'])
        for q, kind in (('gain_normalized', 'gain'), ('phase_deg', 'phase_deg')):
            v = period.get(q)
            if isinstance(v, (int, float)) and math.isfinite(v):
                out[(kind, p)] = (float(v), kind)
    return out


def _entry_key(test, op):
    return (test, round(float(op['load_gv']), 6), round(float(op.get('fcr_n_droop') or 0), 6),
            round(float(op.get('fcr_d_droop') or 0), 6))


@dataclasses.dataclass
class Target:
    """One measured quantity of one test."""

    entry: tuple  # _entry_key
    quantity: str
    period: object  # float for a sine period, else None
    value: float
    uncertainty: float
    unit: str

    @property
    def name(self):
        where = f'{self.entry[0]} at Y0 {self.entry[1]:g}'
        q = self.quantity if self.period is None else f'{self.quantity} at {self.period:g} s'
        return f'{where}: {q}'


def _from_results(path, tests):
    entries, targets = {}, []
    for i, test in enumerate(tests):
        if not isinstance(test, dict) or 'test' not in test:
            raise InputError(f'--report {path}: test {i + 1} has no "test"; expected the '
                             'results JSON of prequal or score --json')
        op = test.get('operating_point') or {}
        if 'load_gv' not in op:
            raise InputError(f'--report {path}: test {i + 1} ({test["test"]}) has no '
                             'operating_point.load_gv; expected the results JSON of prequal')
        name = test['test']
        if kind_of_name(name) == 'replay':
            continue
        key = _entry_key(name, op)
        quantities = test_quantities(test)
        if not quantities:
            continue
        periods = sorted({p for (_q, p) in quantities if p is not None})
        droop, fcr_n = _droops(test.get('product') or parse_test(name).product, op)
        entry = {'test': name, 'initial_gv': float(op['load_gv']), 'droop': droop,
                 'endurance': bool(test.get('endurance'))}
        if fcr_n:
            entry['fcr_n_droop'] = fcr_n
        if periods:
            entry['periods'] = [int(p) if float(p).is_integer() else p for p in periods]
        entries[key] = entry
        for (q, p), (v, unit) in quantities.items():
            kind = unit if unit in DEFAULT_UNCERTAINTY else ('MWs' if 'E_' in q else 'MW')
            targets.append(Target(key, q, p, v, default_uncertainty(kind, v), unit))
    return entries, targets


def kind_of_name(name):
    from ..signals.catalog import parse_test
    try:
        return parse_test(name if not names_a_set(name) else f'{name}:10').kind
    except ValueError:
        return '?'


def _number(path, line, column, text, blank=None):
    if text is None or not str(text).strip():
        if blank is not None:
            return blank
        raise InputError(f'--report {path}, line {line}, column {column}: blank; expected a '
                         'number')
    try:
        value = float(text)
    except ValueError:
        raise InputError(f'--report {path}, line {line}, column {column}: {text!r} is not a '
                         'number') from None
    if not math.isfinite(value):
        raise InputError(f'--report {path}, line {line}, column {column}: {text!r} is not '
                         'finite')
    return value


def _from_csv(path, text):
    rows = list(csv.DictReader(line for line in text.splitlines()
                               if line.strip() and not line.lstrip().startswith('#')))
    need = {'test', 'load_gv', 'droop', 'quantity', 'value'}
    if not rows or not need <= {k.strip() for k in rows[0]}:
        raise InputError(f'--report {path}: expected a header with {", ".join(sorted(need))} '
                         '(and optionally fcr_n_droop, period_s, uncertainty)')
    unknown = [k.strip() for k in rows[0] if k and k.strip() not in REPORT_COLUMNS]
    if unknown:
        raise InputError(f'--report {path}, line 1: unknown column(s) {", ".join(unknown)}; '
                         f'expected {", ".join(REPORT_COLUMNS)}')
    entries, targets, seen = {}, [], {}
    for n, raw in enumerate(rows, start=2):
        row = {k.strip(): (v or '').strip() for k, v in raw.items() if k}
        name = row['test']
        load = _number(path, n, 'load_gv', row['load_gv'])
        droop = _number(path, n, 'droop', row['droop'])
        fcr_n = _number(path, n, 'fcr_n_droop', row.get('fcr_n_droop'), 0.0)
        q = row['quantity']
        sine = names_a_set(name)
        if sine and q not in ('gain', 'phase_deg'):
            raise InputError(f'--report {path}, line {n}, column quantity: {q!r}; a sine set '
                             "takes 'gain' or 'phase_deg'")
        if not sine and not _fitted_row(q):
            raise InputError(f'--report {path}, line {n}, column quantity: {q!r}; expected '
                             f'one of {", ".join(ROW_QUANTITIES)} (or dP_ss_up, dP_ss_down)')
        period = _number(path, n, 'period_s', row.get('period_s')) if sine else None
        value = _number(path, n, 'value', row['value'])
        product = name.split(':')[0]
        fcr_d = product.startswith('fcr-d')
        op = {'load_gv': load, 'fcr_n_droop': fcr_n if fcr_d else droop,
              'fcr_d_droop': droop if fcr_d else 0.0}
        key = _entry_key(name, op)
        entry = entries.setdefault(key, {'test': name, 'initial_gv': load, 'droop': droop})
        if fcr_d and fcr_n:
            entry['fcr_n_droop'] = fcr_n
        if sine:
            entry['periods'] = sorted(set(entry.get('periods', [])) | {
                int(period) if period.is_integer() else period})
        kind = 'gain' if q == 'gain' else 'phase_deg' if q == 'phase_deg' else (
            'MWs' if q.startswith('E_') else 'MW')
        unc = _number(path, n, 'uncertainty', row.get('uncertainty'),
                      default_uncertainty(kind, value))
        if not 1e-6 <= unc <= 1e6:
            raise InputError(f'--report {path}, line {n}, column uncertainty: {unc:g}; '
                             'expected 1e-6 to 1e6 (in the quantity\'s unit)')
        if not abs(value) <= 1e6:
            raise InputError(f'--report {path}, line {n}, column value: {value:g}; expected '
                             'at most 1e6 in size (MW, MWs, a gain or degrees)')
        where = (key, q, period)
        if where in seen:
            raise InputError(f'--report {path}, line {n}: {q} of {name} at Y0 {load:g}'
                             + (f', {period:g} s' if period is not None else '') +
                             f' is given on line {seen[where]} too; expected each quantity of '
                             'a test once')
        seen[where] = n
        targets.append(Target(key, q, period, value, unc, kind))
    return entries, targets


def load_report(path):
    """``(entries, targets)``: programme entries (by test) and the measured quantities."""
    from ..input_files import RESULTS_BYTES, read_text
    path = Path(path)
    text = read_text(path, f'--report {path}', RESULTS_BYTES,
                     'a results JSON or a CSV table of measured quantities')
    if path.suffix.lower() == '.json':
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise InputError(f'--report {path}: not JSON (line {exc.lineno}: {exc.msg})') \
                from None
        tests = data.get('tests') if isinstance(data, dict) else data
        if not isinstance(tests, list):
            raise InputError(f'--report {path}: expected a results JSON with a list of tests')
        entries, targets = _from_results(path, tests)
    elif path.suffix.lower() == '.csv':
        entries, targets = _from_csv(path, text)
    else:
        raise InputError(f'--report {path}: expected a results .json or a .csv table')
    if not targets:
        raise InputError(f'--report {path}: no step, ramp or sine quantity to fit '
                         f'({", ".join(ROW_QUANTITIES)}, sine gain and phase)')
    checked = check_entries(list(entries.values()), f'--report {path}')
    runs = sum(len(e.get('periods') or [0]) for e in checked)
    if runs > MAX_REPORT_RUNS:
        raise InputError(f'--report {path}: {len(checked)} tests, {runs} runs (a sine period is '
                         f'one); at most {MAX_REPORT_RUNS} are fitted (the runs of one parameter '
                         'set are simulated and scored together, and their signals held until '
                         "then; the study's programme is 32): fit a part of the report")
    return dict(zip(entries, checked)), targets


@dataclasses.dataclass
class ReportProblem:
    """Simulate and score the report's tests for parameter sets; residuals in uncertainties."""

    unit: object
    params: list
    entries: dict  # entry key -> programme entry
    targets: list
    edition: str = DEFAULT_EDITION
    calls: int = 0
    lanes: int = 0
    sim_seconds: float = 0.0
    history: list = dataclasses.field(default_factory=list)

    def __post_init__(self):
        self.pairs = build_requests(list(self.entries.values()), self.unit, self.edition)
        self.keys = list(self.entries)

    def run(self, value_sets):
        """Per value set ``{'quantities': {(entry, quantity, period): value}, 'tests'}``."""
        requests = []
        for values in value_sets:
            unit = self.unit.with_overrides(values) if values else self.unit
            requests += [dataclasses.replace(r, unit=unit) for _e, r in self.pairs]
        n = len(self.pairs)
        by_id = {str(e['id']): k for k, e in self.entries.items()}
        out = [None] * len(value_sets)
        held = [None] * len(requests)  # the runs of sets not scored yet
        started = time.monotonic()
        # Scored set by set as soon as its runs are in, and their signals let go: memory is
        # bounded by one batch of the batching rule, whatever the number of value sets.
        for batch, results in simulate_batched(requests):
            self.calls += 1
            for k, res in zip(batch, results):
                held[k] = res
            for i in sorted({k // n for k in batch}):
                if out[i] is None and all(held[i * n + j] is not None for j in range(n)):
                    out[i] = self._score(held[i * n:(i + 1) * n], by_id)
                    held[i * n:(i + 1) * n] = [None] * n  # its signals let go
        self.sim_seconds += time.monotonic() - started
        self.lanes += len(requests)
        return out

    def _score(self, results, by_id):
        """One value set's runs scored: ``{'quantities', 'tests'}``."""
        recordings = [Recording.from_run(res, id=str(e['id']),
                                         group=str(e['id']) if kind_of(r.test).grouped
                                         else '')
                      for (e, r), res in zip(self.pairs, results)]
        singles, sets, _members = score_recordings(recordings, None, self.edition,
                                                   unit=self.unit)
        tests, quantities = [], {}
        for scored in list(singles) + list(sets):
            test = dict(scored.to_dict(), id=str(scored.id))
            tests.append(test)
            key = by_id.get(str(scored.id))
            for (q, p), (v, _u) in test_quantities(test).items():
                quantities[(key, q, p)] = v
        return {'quantities': quantities, 'tests': tests}

    def residual(self, run):
        """``(simulated - measured) / uncertainty`` per target (10 where not computed)."""
        q = run['quantities']
        return np.array([(q[(t.entry, t.quantity, t.period)] - t.value) / t.uncertainty
                         if (t.entry, t.quantity, t.period) in q else 10.0
                         for t in self.targets])


def model_check(problem, run, n_params):
    """Whether the fitted quantities reproduce the report (module docstring)."""
    z = problem.residual(run)
    dof = len(z) - n_params
    chi = float(z @ z)
    p_value = float(chi2.sf(chi, dof)) if dof > 0 else None
    off = [f'{t.name}: {zi:+.1f} uncertainties' for t, zi in zip(problem.targets, z)
           if abs(zi) > Z_MAX]
    problems = list(off)
    if dof <= 0:
        problems.append(f'{len(z)} quantities for {n_params} parameters: no check possible')
    elif p_value < CHI2_P_MIN:
        problems.append(f'chi-square {chi:.1f} for {dof} degrees of freedom (p = '
                        f'{p_value:.1e})')
    explained = not problems
    text = ('the model reproduces the report: every quantity within 3 uncertainties, '
            f'chi-square {chi:.1f} for {dof} degrees of freedom') if explained else (
        'the model does NOT reproduce the report: ' + ' | '.join(problems))
    return {'explained': explained, 'text': text, 'chi2': chi, 'dof': dof,
            'p_value': p_value, 'misfits': off}


def fit_report(problem, max_nfev=30, global_samples=16, profile_points=10):
    """Fit ``problem.params`` to the report; the same result layout as :func:`.fit.fit`."""
    started = time.monotonic()
    params = problem.params
    start = {p.key: p.start for p in params}
    x0, info = global_start(problem, params, {}, np.array([p.start for p in params]),
                            global_samples)
    x, r, jac, record = _solve(problem, params, {}, x0, max_nfev)
    run1 = record.pop('run')
    scales = np.array([p.scale for p in params])
    std, sv = covariance(jac, r, scales)
    check = model_check(problem, run1, len(params))
    # The uncertainties are stated: the 3-sigma level is Delta chi^2 = 9 (s^2 = 1).
    profiles = profile(problem, params, x, r, jac, 1.0, profile_points) \
        if profile_points > 0 else {}
    out, current = {}, {}
    for p, v, s in zip(params, x, std):
        widen = 0.5 * DT if is_quantised(p.key) else 0.0
        half = Z_CI * s + widen
        jlow = p.lower if not math.isfinite(half) else max(p.lower, v - half)
        jhigh = p.upper if not math.isfinite(half) else min(p.upper, v + half)
        reasons = [] if check['explained'] else [
            'the model does not reproduce the report (model_check names the quantities)']
        if p.key in profiles:
            prof = profiles[p.key]
            low = p.lower if prof['low'] is None else max(p.lower, prof['low'] - widen)
            high = p.upper if prof['high'] is None else min(p.upper, prof['high'] + widen)
            for side, word in (('low', 'below'), ('high', 'above')):
                if prof[side] is None:
                    reasons.append(f'the objective does not rise to the 3-sigma level {word} '
                                   f'{v:.4g}')
        else:
            low, high = jlow, jhigh
        if not math.isfinite(half):
            reasons.append('the Jacobian column is zero or degenerate (the report does not '
                           'show this parameter)')
        if max(v - low, high - v) > p.tolerance(v) and not any('3-sigma' in t for t in reasons):
            reasons.append(f'interval half-width {max(v - low, high - v):.3g} exceeds the '
                           f'tolerance {p.tolerance(v):.3g}')
        profile_ci = [float(low), float(high)]
        if not check['explained']:
            lo_s, hi_s = p.search_range(p.start)
            low, high = min(low, lo_s, v), max(high, hi_s, v)
        holds_start = low - 1e-12 <= p.start <= high + 1e-12
        determined = not reasons
        current[p.key] = float(v) if determined or not holds_start else p.start
        out[p.key] = {'value': float(p.clip(current[p.key])), 'start': float(p.start),
                      'ci': [min(low, current[p.key]), max(high, current[p.key])],
                      'ci_profile': profile_ci, 'ci_jacobian': [float(jlow), float(jhigh)],
                      'std': None if not math.isfinite(s) else float(s),
                      'determined': determined, 'unit': p.unit,
                      'reason': '; '.join(reasons) if reasons else None,
                      'value_rule': ('fitted (determined)' if determined else
                                     'start value (inside the interval)' if holds_start else
                                     'fitted (the interval excludes the start value)'),
                      'bounds': [float(p.lower), float(p.upper)],
                      'tolerance': float(p.tolerance(v)), 'fitted_value': float(v),
                      'profile': profiles.get(p.key)}
    final, at_start = problem.run([current, start])
    zf, z0 = problem.residual(final), problem.residual(at_start)
    quantities = []
    for t, a, b in zip(problem.targets, z0, zf):
        q = final['quantities'].get((t.entry, t.quantity, t.period))
        quantities.append({'test': t.entry[0], 'load_gv': t.entry[1], 'quantity': t.quantity,
                           'period_s': t.period, 'measured': t.value,
                           'uncertainty': t.uncertainty, 'unit': t.unit, 'fitted': q,
                           'z_start': float(a), 'z': float(b),
                           'within_uncertainty': bool(abs(b) <= 1.0)})
    return {'parameters': out, 'values': current, 'model_check': check,
            'quantities': quantities, 'predicted_tests': final['tests'],
            'rounds': [dict(record, round=1, global_start=info,
                            singular_values=[float(v) for v in sv])],
            'timing_s': {'total': round(time.monotonic() - started, 2),
                         'simulation': round(problem.sim_seconds, 2)},
            'simulate_calls': problem.calls, 'lanes': problem.lanes}
