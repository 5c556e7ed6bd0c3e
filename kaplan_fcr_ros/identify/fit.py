"""
Fit unit parameters to recorded tests: simulate every log's frequency through the model and
minimise the error in power, and in the GV and blade positions where the log has them, with
``scipy.optimize.least_squares`` (trust-region, bounded).

One evaluation is one batched simulation (:func:`~kaplan_fcr_ros.sim.runner.simulate_batched`,
one call unless its lanes exceed the batching rule's lane-steps): the lanes are the current
parameter set and its finite-difference perturbations (central, one lane up and one down per
parameter), times every log. The Jacobian therefore costs no more wall time than
the residual (lanes are nearly free next to the per-tick loop). A global start evaluates a
Sobol set of parameter sets (again as lanes of one call) and starts from the best.

Residuals: simulated minus measured, per log and signal (power in MW; ``GuideVane`` and
``BladeAng`` as GV position and runner angle in pu), each divided by that signal's own noise
level (:func:`~.honesty.noise_estimate`: from the log's steady holds), so every signal weighs
by what it can tell. With ``offset`` the mean of each log's power residual is removed (a
constant power offset per log is not a parameter of the dynamics: a characteristic that is
off by a constant at that head must not pull the servo parameters).

Intervals and "determined" (docs/identify.md says the same for users):

* ``std`` from the Jacobian at the solution: ``cov = s^2 (J^T J)^+`` with
  ``s^2 = SSR / (N - p)`` (the residual variance, 1 for a model that explains the data to
  the noise), inflated by ``(1 + rho) / (1 - rho)`` for the lag-1 autocorrelation ``rho``;
  ``ci_jacobian = value -/+ 3 std``;
* ``ci`` from the **profile** of the objective (:func:`profile`): where re-fitting the other
  parameters keeps the rise of ``SSR`` below ``9 s^2`` (3 sigma), for delays widened by half
  a sample; without profiles (``profile_points=0``) the Jacobian interval;
* ``determined`` only when the model explains the data (:func:`~.honesty.check_log` for every
  log and signal), the profile is bounded on both sides within the search range, its
  half-width is within the tolerance ``max(0.15 |value|, floor)`` (floor 0.0015 pu for pu
  keys, 0.02 s for s keys, 15 % of the parameter's scale otherwise) and, for a rate limit, the
  recorded motion reached it (:func:`rate_excitation`). Otherwise ``reason`` says why.
  A parameter that is not determined keeps its start value when the profile interval holds
  it, else the fitted value (the data exclude the start).
"""

import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares
from scipy.stats import qmc

from .. import DT
from ..errors import InputError
from ..sim.runner import BATCH_KEYS, RunRequest, simulate_batched
from ..unit_config import field as schema_field
from .honesty import (SIGNAL_NAMES, check_log, crossing, noise_estimate,
                      second_difference_noise)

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

    def search_range(self, value):
        """The range the global start and the profiles search, about ``value``."""
        if self.unit == 'pu':
            lo, hi = 0.0, max(3.0 * value, 0.01)
        elif value > 0:
            lo, hi = value / 2.5, value * 2.5
        else:
            lo, hi = 0.0, 1.0
        return max(lo, self.lower), min(hi, self.upper)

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
    return second_difference_noise(p)


#: Which servo's position signal shows a rate limit.
POSITION_OF = {'guide_vane_servo': 'gv_position', 'runner_servo': 'runner_angle'}
#: Signals every run records (the positions also for the rate-limit check).
RECORDED = ('power_mw', 'gv_position', 'runner_angle')
#: A rate limit counts as reached when the motion's speed comes within this fraction of it.
RATE_REACHED = 0.9
#: Window (s) of the speed estimate from a position signal.
SPEED_WINDOW_S = 0.5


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
    noise: list = field(default_factory=list)  # per log: {signal: noise_estimate()}

    def __post_init__(self):
        if not self.noise:
            self.noise = [{name: noise_estimate(log, name, values)
                           for name, values in log.channels().items()} for log in self.logs]

    def unit_at(self, values):
        """The base unit with ``values`` (dict key -> value) applied."""
        return self.unit.with_overrides(values) if values else self.unit

    def run(self, value_sets, signals=None):
        """
        Simulated signals of every log for each dict in ``value_sets``: a list (per set) of
        lists (per log) of ``{signal: array on the 10 ms grid}``.
        """
        signals = tuple(signals or RECORDED)
        requests = []
        for values in value_sets:
            unit = self.unit_at(values)
            for log in self.logs:
                requests.append(RunRequest(unit, log.test, log.op, log.signal, log.edition))
        n = len(self.logs)
        runs = [None] * len(requests)
        started = time.monotonic()
        for batch, results in simulate_batched(requests, record=signals):
            self.calls += 1
            for k, r in zip(batch, results):
                runs[k] = {name: r[name] for name in signals}
        self.sim_seconds += time.monotonic() - started
        self.lanes += len(requests)
        out = [runs[i * n:(i + 1) * n] for i in range(len(value_sets))]
        return out

    def sampled(self, log, power):
        """Simulated signal (10 ms grid) at the log's sample times."""
        return np.interp(log.t, log.signal.t, power)

    def raw_residuals(self, runs):
        """Per log ``{signal: simulated - measured}`` (power offset removed with ``offset``)."""
        out = []
        for log, run in zip(self.logs, runs):
            parts = {}
            for name, measured in log.channels().items():
                r = self.sampled(log, run[name]) - measured
                if name == 'power_mw' and self.offset:
                    r = r - r.mean()
                parts[name] = r
            out.append(parts)
        return out

    def residual(self, runs):
        """Stacked residuals, each signal in units of its noise, of one parameter set."""
        parts = []
        for noise, raw in zip(self.noise, self.raw_residuals(runs)):
            parts += [r / noise[name]['sigma'] for name, r in raw.items()]
        return np.concatenate(parts)

    def row_blocks(self):
        """``[(log, signal, slice of the stacked residual)]`` in the order of :meth:`residual`."""
        out, row = [], 0
        for log in self.logs:
            for name in log.channels():
                out.append((log, name, slice(row, row + len(log.t))))
                row += len(log.t)
        return out

    def per_log(self, runs):
        """Per-log statistics of one simulated set: power rms, max, offset (MW)."""
        out = []
        for log, run in zip(self.logs, runs):
            r = self.sampled(log, run['power_mw']) - log.power_mw
            offset = float(r.mean()) if self.offset else 0.0
            r = r - offset
            out.append({'rms_mw': float(np.sqrt(np.mean(r * r))),
                        'max_abs_mw': float(np.max(np.abs(r))), 'offset_mw': -offset})
        return out

    def check(self, runs):
        """Per log ``{signal: check_log()}`` of one simulated set against the logs' noise."""
        return [{name: check_log(log, name, r, noise[name]['sigma']) for name, r in raw.items()}
                for log, noise, raw in zip(self.logs, self.noise, self.raw_residuals(runs))]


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
            up, down = perturbed(p, base[p.key])
            sets += [dict(base, **{p.key: up}), dict(base, **{p.key: down})]
            steps.append(up - down)
        runs = self.problem.run(sets)
        r0, jac = jacobian([self.problem.residual(run) for run in runs], steps)
        self.cache = {key: (r0, jac, runs[0])}
        self.problem.history.append(float(0.5 * r0 @ r0))
        return r0, jac, runs[0]

    def fun(self, x):
        return self.evaluate(x)[0]

    def jac(self, x):
        return self.evaluate(x)[1]


def perturbed(p, v):
    """The central-difference pair ``(up, down)`` of parameter ``p`` at ``v``."""
    h = p.step
    up, down = min(v + h, p.upper), max(v - h, p.lower)
    if is_quantised(p.key):
        up, down = p.clip(up), p.clip(down)
    return up, down


def jacobian(residuals, steps):
    """``(r0, J)`` from the residuals of a base set and its (up, down) pairs."""
    r0 = residuals[0]
    jac = np.zeros((len(r0), len(steps)))
    for j, h in enumerate(steps):
        if h > 0:
            jac[:, j] = (residuals[1 + 2 * j] - residuals[2 + 2 * j]) / h
    return r0, jac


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
    lows, highs = zip(*[p.search_range(v) for p, v in zip(free, x0)])
    sampler = qmc.Sobol(len(free), scramble=True, seed=seed)
    points = qmc.scale(sampler.random(samples), lows, highs)
    candidates = [np.asarray(x0, dtype=float)] + list(points)
    sets = []
    for x in candidates:
        values = dict(fixed)
        values.update({p.key: p.clip(v) for p, v in zip(free, x)})
        sets.append(values)
    runs = problem.run(sets)
    costs = [float(np.sum(problem.residual(run) ** 2)) for run in runs]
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
            costs = [float(np.sum(problem.residual(run) ** 2)) for run in problem.run(sets)]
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
    r, jac, run = ev.evaluate(x)
    return x, r, jac, {'free': [p.key for p in free], 'nfev': int(sol.nfev),
                       'status': int(sol.status), 'message': str(sol.message),
                       'cost': float(0.5 * r @ r), 'run': run}


def profile_range(p, value):
    """Where a profile looks: the search ranges about the start and the fitted ``value``."""
    (a, b), (c, d) = p.search_range(p.start), p.search_range(value)
    return min(a, c), max(b, d)


def profile_grid(p, value, half, points):
    """Grid values of parameter ``p`` about ``value``: multiples of the Jacobian half-width
    ``half`` both ways and the ends of the search range (evenly over the range when ``half``
    is not finite); whole samples for delays."""
    lo, hi = profile_range(p, value)
    if math.isfinite(half) and half > 0:
        factors = (0.5, 1.0, 1.5, 2.5, 5.0, 10.0)[:max(1, points // 2 - 1)]
        grid = [value + s * f * half for f in factors for s in (-1, 1)] + [lo, hi]
    else:
        grid = list(np.linspace(lo, hi, max(points, 2)))
    grid = sorted({round(p.clip(min(max(v, lo), hi)), 12) for v in grid} - {round(value, 12)})
    return grid


def profile(problem, params, x, r, jac, s2, points=10):
    """
    Per parameter: ``{'values', 'delta'}`` (the rise of SSR over its minimum, in units of
    ``s2``) with the others re-optimised, and ``low`` / ``high`` where the rise crosses
    ``Z_CI**2`` (None: unbounded within the search range). Two batched simulations.
    """
    p = len(params)
    scales = np.array([q.scale for q in params])
    halves = [Z_CI * s for s in covariance(jac, r, scales)[0]]
    points_all, owners = [], []
    for k, q in enumerate(params):
        others = [j for j in range(p) if j != k]
        for v in profile_grid(q, x[k], halves[k], points):
            y = x.copy()
            y[k] = v
            if others:
                jo = jac[:, others] * scales[others]
                step = np.linalg.lstsq(jo, -(r + jac[:, k] * (v - x[k])), rcond=1e-8)[0]
                y[others] = x[others] + step * scales[others]
            y = np.array([params[j].clip(min(max(y[j], params[j].lower), params[j].upper))
                          for j in range(p)])
            y[k] = v
            points_all.append(y)
            owners.append(k)
    # One call: every grid point with the central differences of the parameters refitted.
    sets, layout = [], []
    for y, k in zip(points_all, owners):
        base = {q.key: q.clip(v) for q, v in zip(params, y)}
        layout.append(len(sets))
        sets.append(base)
        for j, q in enumerate(params):
            if j != k:
                up, down = perturbed(q, base[q.key])
                sets += [dict(base, **{q.key: up}), dict(base, **{q.key: down})]
    runs = problem.run(sets)
    refined = []
    costs_linear = []
    for (y, k), first in zip(zip(points_all, owners), layout):
        others = [j for j in range(p) if j != k]
        n_sets = 1 + 2 * len(others)
        residuals = [problem.residual(run) for run in runs[first:first + n_sets]]
        steps = []
        for j in others:
            up, down = perturbed(params[j], params[j].clip(y[j]))
            steps.append(up - down)
        r0, jo = jacobian(residuals, steps)
        costs_linear.append(float(r0 @ r0))
        z = y.copy()
        if others:
            step = np.linalg.lstsq(jo * scales[others], -r0, rcond=1e-8)[0]
            z[others] = y[others] + step * scales[others]
            z = np.array([params[j].clip(min(max(z[j], params[j].lower), params[j].upper))
                          for j in range(p)])
            z[k] = y[k]
        refined.append(z)
    runs2 = problem.run([{q.key: q.clip(v) for q, v in zip(params, z)} for z in refined]) \
        if p > 1 else [None] * len(refined)
    ssr0 = float(r @ r)
    level = Z_CI ** 2
    out = {}
    for k, q in enumerate(params):
        values, delta = [x[k]], [0.0]
        for i, owner in enumerate(owners):
            if owner != k:
                continue
            cost = costs_linear[i]
            if runs2[i] is not None:
                rr = problem.residual(runs2[i])
                cost = min(cost, float(rr @ rr))
            values.append(float(points_all[i][k]))
            delta.append((cost - ssr0) / max(s2, 1e-300))
        low = crossing(values, delta, level, x[k], -1)
        high = crossing(values, delta, level, x[k], +1)
        best = int(np.argmin(delta))
        out[q.key] = {'values': values, 'delta': delta, 'low': low, 'high': high,
                      'level': level, 'search_range': list(profile_range(q, x[k])),
                      'lowest': {'value': values[best], 'delta': delta[best]}}
    return out


def position_speeds(log, positions):
    """``(opening, closing)`` peak speeds (pu/s, both >= 0) of a position series at ``log.t``."""
    k = max(1, int(round(SPEED_WINDOW_S * log.rate_hz)))
    if len(positions) <= k:
        return 0.0, 0.0
    v = (positions[k:] - positions[:-k]) / (log.t[k:] - log.t[:-k])
    return float(max(v.max(), 0.0)), float(max(-v.min(), 0.0))


def rate_excitation(problem, run, key, value):
    """
    Whether the motion reached rate limit ``key`` at ``value``: its peak speed in that
    direction, from the logs' position column of that servo (else from the simulated position
    at the fitted values), against ``RATE_REACHED * value``. None for a key that is no rate.
    """
    block, name = key.split('.', 1)
    if name not in ('rate_open_pu_s', 'rate_close_pu_s') or block not in POSITION_OF:
        return None
    signal = POSITION_OF[block]
    peak, sources = 0.0, set()
    for log, sim in zip(problem.logs, run):
        if signal in log.positions:
            series, source = log.positions[signal], f'the logs\' {SIGNAL_NAMES[signal]}'
        else:
            series, source = problem.sampled(log, sim[signal]), \
                f'the simulated {SIGNAL_NAMES[signal]} (not logged)'
        opening, closing = position_speeds(log, series)
        peak = max(peak, opening if name == 'rate_open_pu_s' else closing)
        sources.add(source)
    reached = peak >= RATE_REACHED * value
    return {'peak_speed_pu_s': peak, 'source': ', '.join(sorted(sources)),
            'reached': bool(reached)}


def _model_check(problem, run):
    """Per log ``{signal: check}`` and the overall verdict dict."""
    checks = problem.check(run)
    misfit = []
    for log, per_signal in zip(problem.logs, checks):
        for name, c in per_signal.items():
            if not c['explained']:
                misfit.append(f'{log.name} ({log.test.name}), {SIGNAL_NAMES[name]}: '
                              + '; '.join(c['problems']))
    explained = not misfit
    text = ('the model explains the data: every signal of every log is fitted to its noise, '
            'with white residuals') if explained else (
        'the model does NOT explain the data (a parameter not fitted, or the model structure, '
        'differs from the unit): ' + ' | '.join(misfit))
    return checks, {'explained': explained, 'text': text, 'misfits': misfit}


def fit(problem, max_nfev=30, global_samples=16, profile_points=10):
    """
    Fit ``problem.params``; returns a dict with per-key results, per-log statistics, the
    model check and the optimiser's record.

    Round 1 fits every parameter jointly (from the best global start), checks the model
    against the noise (:func:`_model_check`), profiles each parameter (:func:`profile`,
    ``profile_points`` per parameter; 0 = Jacobian intervals only) and judges it (module
    docstring). Parameters not determined keep their start value when their interval holds
    it (else the fitted value); round 2 refits the determined ones with those fixed, and its
    values are kept only if every one stays inside its round-1 interval. Intervals are always
    those of round 1.
    """
    started = time.monotonic()
    params = problem.params
    start = {p.key: p.start for p in params}
    scales = np.array([p.scale for p in params])
    x0, info = global_start(problem, params, {}, np.array([p.start for p in params]),
                            global_samples)
    x, r, jac, record = _solve(problem, params, {}, x0, max_nfev)
    run1 = record.pop('run')
    blocks = problem.row_blocks()
    inflation = float(np.mean([autocorrelation_inflation(r[rows]) for _l, _n, rows in blocks]))
    std, sv = covariance(jac, r, scales, inflation)
    s2 = float(r @ r) / max(len(r) - len(params), 1) * inflation
    checks1, verdict = _model_check(problem, run1)
    profiles = profile(problem, params, x, r, jac, s2, profile_points) \
        if profile_points > 0 else {}
    record.update(round=1, singular_values=[float(v) for v in sv], global_start=info,
                  autocorrelation_inflation=inflation, variance=s2)
    rounds = [record]
    judged = {}
    for p, v, s in zip(params, x, std):
        widen = 0.5 * DT if is_quantised(p.key) else 0.0
        half = Z_CI * s + widen
        jlow = p.lower if not math.isfinite(half) else max(p.lower, v - half)
        jhigh = p.upper if not math.isfinite(half) else min(p.upper, v + half)
        tolerance = p.tolerance(v)
        reasons = []
        if not verdict['explained']:
            reasons.append('the model does not explain the data (model_check names the tests '
                           'and time ranges)')
        if p.key in profiles:
            prof = profiles[p.key]
            low = p.lower if prof['low'] is None else max(p.lower, prof['low'] - widen)
            high = p.upper if prof['high'] is None else min(p.upper, prof['high'] + widen)
            search = prof['search_range']
            if prof['low'] is None:
                reasons.append(f'the objective does not rise to the 3-sigma level below '
                               f'{v:.4g} (searched down to {search[0]:.4g})')
            if prof['high'] is None:
                reasons.append(f'the objective does not rise to the 3-sigma level above '
                               f'{v:.4g} (searched up to {search[1]:.4g})')
            profile_half = max(v - low, high - v)
        else:
            low, high, profile_half = jlow, jhigh, half
        if not math.isfinite(half):
            reasons.append('the Jacobian column is zero or degenerate (the logs do not show '
                           'this parameter)')
        if profile_half > tolerance and not any('3-sigma' in t for t in reasons):
            reasons.append(f'interval half-width {profile_half:.3g} exceeds the tolerance '
                           f'{tolerance:.3g}')
        profile_ci = [float(low), float(high)]
        if not verdict['explained']:
            # The misfit's bias is not in any interval: no narrow interval is given; the
            # whole search range (and the profile interval, if wider) is what remains.
            lo_s, hi_s = profile_range(p, v)
            low, high = min(low, lo_s, v), max(high, hi_s, v)
        excitation = rate_excitation(problem, run1, p.key, v)
        if excitation is not None and not excitation['reached']:
            reasons.append(f'rate limit not reached: the peak speed in {excitation["source"]} '
                           f'is {excitation["peak_speed_pu_s"]:.4g} pu/s, below '
                           f'{RATE_REACHED:g} x {v:.4g}')
        judged[p.key] = {'fitted': float(v), 'std': float(s), 'half': float(half),
                         'ci': [float(low), float(high)], 'ci_profile': profile_ci,
                         'ci_jacobian': [float(jlow), float(jhigh)],
                         'determined': not reasons, 'reasons': reasons,
                         'excitation': excitation}
    # Which log alone would determine each parameter (its rows of J, the pooled s^2, all
    # parameters free, Jacobian rule): a by-product of the same Jacobian.
    s2_plain = float(r @ r) / max(len(r) - len(params), 1)
    by_log = {p.key: [] for p in params}
    for log in problem.logs:
        rows = np.concatenate([np.arange(len(r))[sl] for lg, _n, sl in blocks if lg is log])
        part = jac[rows]
        std_log, _sv = covariance(part, np.full(part.shape[0], math.sqrt(s2_plain)), scales,
                                  inflation)
        for p, v, sl in zip(params, x, std_log):
            half = Z_CI * sl + (0.5 * DT if is_quantised(p.key) else 0.0)
            if half <= p.tolerance(v):
                by_log[p.key].append(log.name)
    current = {}
    for p in params:
        j = judged[p.key]
        holds_start = j['ci'][0] - 1e-12 <= p.start <= j['ci'][1] + 1e-12
        current[p.key] = j['fitted'] if j['determined'] or not holds_start else p.start
        j['value_rule'] = ('fitted (determined)' if j['determined'] else
                           'start value (inside the interval)' if holds_start else
                           'fitted (the interval excludes the start value)')
    free = [p for p in params if judged[p.key]['determined']]
    if free and len(free) < len(params):
        fixed = {k: v for k, v in current.items() if k not in {p.key for p in free}}
        x2, r2, _jac2, record2 = _solve(problem, free, fixed,
                                        np.array([current[p.key] for p in free]), max_nfev)
        record2.pop('run')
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
                      'ci_jacobian': j['ci_jacobian'], 'ci_profile': j['ci_profile'],
                      'std': None if not math.isfinite(j['std']) else float(j['std']),
                      'determined': j['determined'], 'unit': p.unit,
                      'reason': '; '.join(j['reasons']) if j['reasons'] else None,
                      'value_rule': j['value_rule'],
                      'bounds': [float(p.lower), float(p.upper)],
                      'tolerance': float(p.tolerance(j['fitted'])),
                      'fitted_value': j['fitted'],
                      'determined_by_one_log': by_log[p.key]}
        if j['excitation'] is not None:
            out[p.key]['excitation'] = j['excitation']
        if p.key in profiles:
            out[p.key]['profile'] = profiles[p.key]
    stats_start = problem.per_log(r_start)
    stats_final = problem.per_log(final)
    checks_final = problem.check(final)
    tests = []
    for log, noise, s0, s1, c1, cf in zip(problem.logs, problem.noise, stats_start,
                                          stats_final, checks1, checks_final):
        sigma = noise['power_mw']['sigma']
        tests.append(dict(log.to_dict(), rms_start_mw=s0['rms_mw'], rms_mw=s1['rms_mw'],
                          max_abs_mw=s1['max_abs_mw'], offset_mw=s1['offset_mw'],
                          noise_mw=sigma, noise_source=noise['power_mw']['source'],
                          noise=noise,
                          within_twice_noise=bool(s1['rms_mw'] <= 2 * sigma),
                          explained=all(c['explained'] for c in c1.values()),
                          check=c1, check_final=cf))
    return {'parameters': out, 'values': current, 'tests': tests, 'rounds': rounds,
            'model_check': verdict,
            'simulated': [run['power_mw'] for run in final],
            'start_simulated': [run['power_mw'] for run in r_start],
            'simulated_runs': final,
            'timing_s': {'total': round(time.monotonic() - started, 2),
                         'simulation': round(problem.sim_seconds, 2)},
            'simulate_calls': problem.calls, 'lanes': problem.lanes}
