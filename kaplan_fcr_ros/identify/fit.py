"""
Fit unit parameters to recorded tests: simulate every log's frequency through the model and
minimise the power error with ``scipy.optimize.least_squares`` (trust-region, bounded).

One evaluation is ONE batched :func:`~kaplan_fcr_ros.sim.runner.simulate` call: the lanes are
the current parameter set and its finite-difference perturbations (central, one lane up and
one down per parameter), times every log. The Jacobian therefore costs no more wall time than
the residual (lanes are nearly free next to the per-tick loop). A global start evaluates a
Sobol set of parameter sets (again as lanes of one call) and starts from the best.

Residuals: simulated minus measured power (MW) at the log's sample times; with ``offset`` the
mean of each log's residual is removed (a constant power offset per log is not a parameter of
the dynamics: a characteristic that is off by a constant at that head must not pull the
servo parameters).

Confidence intervals and "determined" (documented in the README):

* ``std`` from the Jacobian at the solution: ``cov = s^2 (J^T J)^+`` with
  ``s^2 = SSR / (N - p)`` (the residual variance), a pseudo-inverse on scaled columns;
* ``std`` is inflated by ``sqrt((1 + rho) / (1 - rho))`` for the lag-1 autocorrelation
  ``rho`` of the residuals (effective number of independent samples; 1 for white noise);
* ``ci = value -/+ 3 std`` (99.7 % for a normal, linear model; the model is not smooth in
  delays, dead bands and backlash), for delays widened by half a sample (delays are whole
  samples), clipped to the parameter's bounds;
* ``determined``: the CI half-width is within the tolerance ``max(0.15 |value|, floor)``,
  floor 0.0015 pu for dead bands and backlash (pu keys), 0.02 s for times (s keys), 15 % of
  the parameter's scale otherwise. A parameter that is not determined is reported at its
  start value (see :func:`fit`).
"""

import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares
from scipy.stats import qmc

from .. import DT
from ..errors import InputError
from ..sim.runner import BATCH_KEYS, RunRequest, simulate
from ..unit_config import field as schema_field

DEFAULT_KEYS = (
    'guide_vane_servo.time_constant_s', 'guide_vane_servo.delay_s',
    'guide_vane_servo.dead_band_pu', 'guide_vane_servo.backlash_pu',
    'runner_servo.time_constant_s', 'runner_servo.delay_s',
    'runner_servo.dead_band_pu', 'runner_servo.backlash_pu',
    'waterway.water_time_constant_s', 'waterway.compensation_time_constant_s',
)
#: Keys every lane of a batch must share: the runner's rule (sim.runner.BATCH_KEYS), so not
#: fitted (one simulate call holds every lane of an evaluation).
SHARED_KEYS = BATCH_KEYS
RELATIVE_TOLERANCE = 0.15
#: Intervals are +-3 standard deviations (99.7 % for a normal, linear model): the model is not
#: smooth in delays, dead bands and backlash, so the linearised sigma is taken wider than 99 %.
Z_CI = 3.0


def is_quantised(key):
    """Delays are whole samples in the model (round(T_del / dt))."""
    return key.endswith('delay_s')


@dataclass
class Parameter:
    """One fitted dotted key: bounds, scale, finite-difference step and tolerance."""

    key: str
    start: float
    lower: float
    upper: float
    unit: str

    @property
    def scale(self):
        floor = {'s': 0.1, 'pu': 0.002}.get(self.unit)
        if floor is None:
            span = self.upper - self.lower
            floor = 0.01 * span if math.isfinite(span) else 1.0
        return max(abs(self.start), floor)

    @property
    def step(self):
        return 2 * DT if is_quantised(self.key) else 0.02 * self.scale

    def tolerance(self, value):
        floor = {'s': 0.02, 'pu': 0.0015}.get(self.unit, RELATIVE_TOLERANCE * self.scale)
        return max(RELATIVE_TOLERANCE * abs(value), floor)

    def clip(self, value):
        value = min(max(value, self.lower), self.upper)
        return round(value / DT) * DT if is_quantised(self.key) else value


def parameters(unit, keys=None):
    """The :class:`Parameter` list for dotted ``keys`` (default ``DEFAULT_KEYS``)."""
    out = []
    for key in keys or DEFAULT_KEYS:
        key = key.strip()
        try:
            spec = schema_field(key)
        except ValueError as exc:
            raise InputError(f'--fit {key}: {exc}') from None
        if spec.kind is not float or key in SHARED_KEYS:
            raise InputError(f'--fit {key}: not a number the lanes of one simulation may '
                             'differ in; expected a dotted numeric unit key such as '
                             'waterway.water_time_constant_s')
        if key in [p.key for p in out]:
            raise InputError(f'--fit {key}: named twice')
        start = float(unit.get(key))
        lower, upper = spec.minimum, spec.maximum
        if not (math.isfinite(lower) and math.isfinite(upper)):
            raise InputError(f'--fit {key}: has no finite range to search in')
        out.append(Parameter(key, start, lower, upper, spec.unit))
    if not out:
        raise InputError('--fit: expected at least one dotted unit key')
    return out


def noise_level(p):
    """Robust white-noise level (MW) of a measured series from its second differences."""
    d2 = np.diff(np.asarray(p, dtype=float), 2)
    if len(d2) < 3:
        return float('nan')
    mad = np.median(np.abs(d2 - np.median(d2)))
    return float(1.4826 * mad / math.sqrt(6.0))


@dataclass
class Problem:
    """The logs, the base unit, the fitted parameters and the bookkeeping of one fit."""

    logs: list
    unit: object  # UnitConfig
    params: list
    offset: bool = True
    calls: int = 0
    lanes: int = 0
    sim_seconds: float = 0.0
    history: list = field(default_factory=list)

    def unit_at(self, values):
        """The base unit with ``values`` (dict key -> value) applied."""
        return self.unit.with_overrides(values) if values else self.unit

    def run(self, value_sets):
        """Simulated power of every log for each dict in ``value_sets``: list of lists."""
        requests = []
        for values in value_sets:
            unit = self.unit_at(values)
            for log in self.logs:
                requests.append(RunRequest(unit, log.test, log.op, log.signal, log.edition))
        started = time.monotonic()
        results = simulate(requests, progress=False, record=('power_mw',))
        self.sim_seconds += time.monotonic() - started
        self.calls += 1
        self.lanes += len(requests)
        n = len(self.logs)
        return [[r['power_mw'] for r in results[i * n:(i + 1) * n]]
                for i in range(len(value_sets))]

    def sampled(self, log, power):
        """Simulated power (10 ms grid) at the log's sample times."""
        return np.interp(log.t, log.signal.t, power)

    def residual(self, powers):
        """Stacked residuals (MW) of one parameter set's simulated powers."""
        parts = []
        for log, power in zip(self.logs, powers):
            r = self.sampled(log, power) - log.power_mw
            if self.offset:
                r = r - r.mean()
            parts.append(r)
        return np.concatenate(parts)

    def per_log(self, powers):
        """Per-log statistics of one simulated set: rms, max, offset (MW)."""
        out = []
        for log, power in zip(self.logs, powers):
            r = self.sampled(log, power) - log.power_mw
            offset = float(r.mean()) if self.offset else 0.0
            r = r - offset
            out.append({'rms_mw': float(np.sqrt(np.mean(r * r))),
                        'max_abs_mw': float(np.max(np.abs(r))), 'offset_mw': -offset})
        return out


class _Evaluator:
    """Residual and central-difference Jacobian of the free parameters from one simulate()."""

    def __init__(self, problem, free, fixed):
        self.problem, self.free, self.fixed = problem, free, fixed
        self.cache = {}

    def values(self, x):
        out = dict(self.fixed)
        out.update({p.key: p.clip(v) for p, v in zip(self.free, x)})
        return out

    def evaluate(self, x):
        key = tuple(np.round(x, 12))
        if key in self.cache:
            return self.cache[key]
        base = self.values(x)
        sets, steps = [base], []
        for p in self.free:
            v = base[p.key]
            h = p.step
            up, down = min(v + h, p.upper), max(v - h, p.lower)
            if is_quantised(p.key):
                up, down = p.clip(up), p.clip(down)
            sets += [dict(base, **{p.key: up}), dict(base, **{p.key: down})]
            steps.append(up - down)
        powers = self.problem.run(sets)
        residuals = [self.problem.residual(pw) for pw in powers]
        r0 = residuals[0]
        jac = np.zeros((len(r0), len(self.free)))
        for j, h in enumerate(steps):
            if h > 0:
                jac[:, j] = (residuals[1 + 2 * j] - residuals[2 + 2 * j]) / h
        self.cache = {key: (r0, jac, powers[0])}
        self.problem.history.append(float(0.5 * r0 @ r0))
        return r0, jac, powers[0]

    def fun(self, x):
        return self.evaluate(x)[0]

    def jac(self, x):
        return self.evaluate(x)[1]


def autocorrelation_inflation(residual):
    """``(1 + rho) / (1 - rho)`` for the lag-1 autocorrelation ``rho >= 0`` of residuals."""
    r = np.asarray(residual, dtype=float)
    r = r - r.mean()
    denominator = float(r @ r)
    if len(r) < 3 or denominator == 0:
        return 1.0
    rho = min(max(float(r[1:] @ r[:-1]) / denominator, 0.0), 0.95)
    return (1 + rho) / (1 - rho)


def covariance(jac, residual, scales, inflation=1.0):
    """``(std per column, singular values of the scaled Jacobian)``; inf where undetermined."""
    n, p = jac.shape
    if p == 0:
        return np.zeros(0), np.zeros(0)
    js = jac * scales
    s2 = float(residual @ residual) / max(n - p, 1) * inflation
    u, sv, vt = np.linalg.svd(js, full_matrices=False)
    keep = sv > sv.max() * 1e-8 if sv.max() > 0 else np.zeros_like(sv, dtype=bool)
    inv = np.where(keep, 1.0 / np.where(keep, sv, 1.0) ** 2, 0.0)
    cov = (vt.T * inv) @ vt * s2
    std = np.sqrt(np.maximum(np.diag(cov), 0.0)) * scales
    # A direction dropped by the cut-off leaves its parameters undetermined.
    weak = np.abs(vt[~keep]).max(axis=0) > 1e-3 if (~keep).any() else np.zeros(p, bool)
    std = np.where(weak | (np.abs(jac).max(axis=0) == 0), np.inf, std)
    return std, sv


def global_start(problem, free, fixed, x0, samples=16, seed=0):
    """The best of ``x0`` and a scrambled Sobol set over each parameter's search range."""
    if not free or samples <= 0:
        return x0, None
    lows, highs = [], []
    for p, v in zip(free, x0):
        if p.unit == 'pu':
            lo, hi = 0.0, max(3.0 * v, 0.01)
        elif v > 0:
            lo, hi = v / 2.5, v * 2.5
        else:
            lo, hi = 0.0, 1.0
        lows.append(max(lo, p.lower))
        highs.append(min(hi, p.upper))
    sampler = qmc.Sobol(len(free), scramble=True, seed=seed)
    points = qmc.scale(sampler.random(samples), lows, highs)
    candidates = [np.asarray(x0, dtype=float)] + list(points)
    sets = []
    for x in candidates:
        values = dict(fixed)
        values.update({p.key: p.clip(v) for p, v in zip(free, x)})
        sets.append(values)
    powers = problem.run(sets)
    costs = [float(np.sum(problem.residual(pw) ** 2)) for pw in powers]
    best = int(np.argmin(costs))
    return candidates[best], {'candidates': len(candidates), 'best': best,
                              'cost_start': 0.5 * costs[0], 'cost_best': 0.5 * costs[best]}


def polish_delays(problem, free, fixed, x):
    """Coordinate search of the quantised delays by whole samples (+-1, +-2), one call each."""
    x = np.array(x, dtype=float)
    for _round in range(2):
        moved = False
        for j, p in enumerate(free):
            if not is_quantised(p.key):
                continue
            trials = [p.clip(x[j] + k * DT) for k in (0, -2, -1, 1, 2)]
            sets = []
            for v in trials:
                values = dict(fixed)
                values.update({q.key: q.clip(w) for q, w in zip(free, x)})
                values[p.key] = v
                sets.append(values)
            costs = [float(np.sum(problem.residual(pw) ** 2)) for pw in problem.run(sets)]
            best = int(np.argmin(costs))
            if best and costs[best] < costs[0]:
                x[j], moved = trials[best], True
        if not moved:
            break
    return x


def _solve(problem, free, fixed, x0, max_nfev):
    """Local least-squares from ``x0`` and the delay polish; ``(x, residual, jac, record)``."""
    ev = _Evaluator(problem, free, fixed)
    lo = np.array([p.lower for p in free])
    hi = np.array([p.upper for p in free])
    sol = least_squares(ev.fun, np.clip(x0, lo, hi), jac=ev.jac, bounds=(lo, hi),
                        x_scale=np.array([p.scale for p in free]), method='trf',
                        max_nfev=max_nfev, ftol=1e-6, xtol=1e-4)
    x = polish_delays(problem, free, fixed, sol.x)
    x = np.array([p.clip(v) for p, v in zip(free, x)])
    r, jac, _power = ev.evaluate(x)
    return x, r, jac, {'free': [p.key for p in free], 'nfev': int(sol.nfev),
                       'status': int(sol.status), 'message': str(sol.message),
                       'cost': float(0.5 * r @ r)}


def fit(problem, max_nfev=30, global_samples=16):
    """
    Fit ``problem.params``; returns a dict with per-key results, per-log statistics and the
    optimiser's record.

    Round 1 fits every parameter jointly (from the best global start) and judges each from the
    joint covariance. Parameters not determined go back to their start values; round 2 refits
    the determined ones with those fixed, and its values are kept only if every one stays
    inside its round-1 interval (otherwise the fixed start values would bias them, and the
    round-1 values are kept). Intervals are always the joint ones of round 1.
    """
    started = time.monotonic()
    params = problem.params
    start = {p.key: p.start for p in params}
    scales = np.array([p.scale for p in params])
    x0, info = global_start(problem, params, {}, np.array([p.start for p in params]),
                            global_samples)
    x, r, jac, record = _solve(problem, params, {}, x0, max_nfev)
    inflation = float(np.mean([autocorrelation_inflation(part) for part in
                               np.split(r, np.cumsum([len(log.t) for log in problem.logs])[:-1])]))
    std, sv = covariance(jac, r, scales, inflation)
    record.update(round=1, singular_values=[float(v) for v in sv], global_start=info,
                  autocorrelation_inflation=inflation)
    rounds = [record]
    judged = {}
    for p, v, s in zip(params, x, std):
        half = Z_CI * s + (0.5 * DT if is_quantised(p.key) else 0.0)
        low = p.lower if not math.isfinite(half) else max(p.lower, v - half)
        high = p.upper if not math.isfinite(half) else min(p.upper, v + half)
        judged[p.key] = {'fitted': float(v), 'std': float(s), 'half': float(half),
                         'ci': [float(low), float(high)],
                         'determined': bool(half <= p.tolerance(v))}
    # Which log alone would determine each parameter (its rows of J, the pooled s^2, all
    # parameters free): a by-product of the same Jacobian, no further simulation.
    s2 = float(r @ r) / max(len(r) - len(params), 1)
    by_log, row = {p.key: [] for p in params}, 0
    for log in problem.logs:
        rows = slice(row, row + len(log.t))
        row += len(log.t)
        part = jac[rows]
        std_log, _sv = covariance(part, np.full(part.shape[0], math.sqrt(s2)), scales,
                                  inflation)
        for p, v, sl in zip(params, x, std_log):
            half = Z_CI * sl + (0.5 * DT if is_quantised(p.key) else 0.0)
            if half <= p.tolerance(v):
                by_log[p.key].append(log.name)
    current = {p.key: (judged[p.key]['fitted'] if judged[p.key]['determined'] else p.start)
               for p in params}
    free = [p for p in params if judged[p.key]['determined']]
    if free and len(free) < len(params):
        fixed = {k: v for k, v in current.items() if k not in {p.key for p in free}}
        x2, r2, _jac2, record2 = _solve(problem, free, fixed,
                                        np.array([current[p.key] for p in free]), max_nfev)
        inside = all(judged[p.key]['ci'][0] - 1e-12 <= v <= judged[p.key]['ci'][1] + 1e-12
                     for p, v in zip(free, x2))
        record2.update(round=2, kept=bool(inside))
        rounds.append(record2)
        if inside:
            current.update({p.key: float(v) for p, v in zip(free, x2)})
    final, r_start = problem.run([current, start])  # both as lanes of one call
    out = {}
    for p in params:
        j = judged[p.key]
        value = p.clip(current[p.key])
        low, high = j['ci']
        out[p.key] = {'value': float(value), 'start': float(p.start),
                      'ci': [min(low, value), max(high, value)],
                      'std': None if not math.isfinite(j['std']) else float(j['std']),
                      'determined': j['determined'], 'unit': p.unit,
                      'bounds': [float(p.lower), float(p.upper)],
                      'tolerance': float(p.tolerance(j['fitted'])),
                      'fitted_value': j['fitted'],
                      'determined_by_one_log': by_log[p.key]}
    stats_start = problem.per_log(r_start)
    stats_final = problem.per_log(final)
    tests = []
    for log, s0, s1 in zip(problem.logs, stats_start, stats_final):
        noise = noise_level(log.power_mw)
        tests.append(dict(log.to_dict(), rms_start_mw=s0['rms_mw'], rms_mw=s1['rms_mw'],
                          max_abs_mw=s1['max_abs_mw'], offset_mw=s1['offset_mw'],
                          noise_mw=noise,
                          within_twice_noise=bool(math.isfinite(noise)
                                                  and s1['rms_mw'] <= 2 * noise)))
    return {'parameters': out, 'values': current, 'tests': tests, 'rounds': rounds,
            'simulated': final, 'start_simulated': r_start,
            'timing_s': {'total': round(time.monotonic() - started, 2),
                         'simulation': round(problem.sim_seconds, 2)},
            'simulate_calls': problem.calls, 'lanes': problem.lanes}
