"""
Score a recorded run: from sampled signals and the run's metadata to a :class:`TestResult`.

One entry point for live runs, bags and imported field measurements: ``score_run`` for step,
ramp and replay tests and for one sine period, ``score_sine_group`` for a product's set of
sine periods (one ``F(jw)``).
"""

import numpy as np

from .. import DT
from ..signals.editions import (DEFAULT_EDITION, load_edition, missing_sine_periods,
                                reduction_range)
from .by_kind import scorer
from .events import endurance_of
from .latency import check_latencies
from .results import TestResult
from .settings import EvaluationSettings
from .series import NotEvaluable, check_series
from .settle import check_settle
from .setpoints import check_setpoints, setpoint_record
from .sine import score_sine_set


def _base(meta, edition):
    endurance = None
    if meta.get('kind') in ('step', 'ramp'):
        try:
            endurance = endurance_of(meta, edition)
        except (KeyError, TypeError, ValueError):
            endurance = None
    return TestResult(test=meta.get('test', '?'), product=meta.get('product', ''),
                      direction=meta.get('direction', ''), edition=str(edition),
                      operating_point=meta.get('operating_point') or {},
                      capacity_mw=meta.get('capacity_mw'), source=meta.get('source', ''),
                      endurance=endurance)


def score_run(t, signals, meta, settings=None, edition=None, partial=False):
    """
    Score one run.

    Parameters
    ----------
    t : array
        Time (s).
    signals : dict
        ``frequency`` (Hz) and ``power_mw`` (MW); optionally ``performance_up`` /
        ``performance_down`` (bool) for Requirement 13.
    meta : dict
        The run's metadata (``kind``, ``product``, ``direction``, ``capacity_mw``, ``events``,
        ``edition``...), as written to ``run/metadata``.
    settings : EvaluationSettings
    edition : str
        Overrides the edition in ``meta``.
    partial : bool
        Data of a run still going: give the requirements already determinable (ramp tests)
        and list the others in ``notes`` as pending.

    Returns
    -------
    TestResult (``evaluable`` False, with the reason in ``notes``, when the data cannot
    answer).
    """
    settings = settings or EvaluationSettings()
    edition = str(edition or meta.get('edition') or DEFAULT_EDITION)
    data = load_edition(edition)
    result = _base(meta, edition)
    # An interrupted or failed run found on loading (recordings.load_bag), or implausible
    # samples (evaluation/plausibility.py), or a field log inconsistent with itself, its file
    # name or the edition (evaluation/consistency.py): the data remaining are no verdict.
    rejected = meta.get('incomplete') or (meta.get('plausibility') or {}).get('not_evaluable') \
        or (meta.get('consistency') or {}).get('not_evaluable')
    # The real-time gate comes first and its figures are always given (``result.timing``),
    # also when the run is rejected for another reason: the live evaluator gives them too.
    if 'setpoints' not in meta and signals.get('gv_setpoint') is not None:
        # An in-process run: its setpoints are a per-tick signal (a bag's and a live run's
        # come in the order published, recordings.load_bag and the evaluator).
        meta = dict(meta, setpoints=setpoint_record(signals['gv_setpoint'],
                                                    signals.get('frequency', ()), meta))
    reasons = []
    # The tick gate, the latency gates, then the governor's setpoints (range, start, response)
    # and the unit's state at the end of the settle phase.
    for check in (check_timing, check_latencies, check_setpoints, _check_settle):
        try:
            check(result, meta, settings, partial, signals)
        except NotEvaluable as exc:
            reasons.append(str(exc))
    reasons += [rejected] if rejected else []
    if reasons:
        result.evaluable = False
        result.notes.extend(reasons)
        return result
    try:
        t, f, p = check_series(t, signals.get('frequency'), signals.get('power_mw'),
                               names=('frequency', 'power'))
        _score_into(result, t, f, p, signals, meta, settings, data, partial)
    except NotEvaluable as exc:
        result.evaluable = False
        result.notes.append(str(exc))
    return result


def _check_settle(result, meta, _settings, _partial, signals):
    check_settle(result, meta, signals.get('power_mw'), signals.get('gv_position'))


def check_timing(result, meta, settings, partial=False, _signals=None):
    """
    The real-time quality gate: a run recorded in real time (``meta['mode'] == 'realtime'``)
    is scored only when its ticks kept time (``settings.realtime_max_late_share`` and
    ``realtime_max_lateness_s`` against ``meta['timing']``). The figures go to
    ``result.timing``; NotEvaluable, naming them, when the limits are broken or the timing is
    missing (a partial result of a run still going is not gated: its timing comes at the end).
    """
    if meta.get('mode') != 'realtime':
        return
    timing = meta.get('timing')
    if not timing:
        if partial:
            return
        raise NotEvaluable('real-time run without a timing record (run/metadata "timing"): '
                           'cannot tell whether its ticks kept time')
    ticks = int(timing.get('ticks') or 0)
    late = int(timing.get('late_ticks') or 0)
    share = float(timing['late_share']) if timing.get('late_share') is not None else \
        (late / ticks if ticks else 1.0)
    worst = float(timing.get('lateness_max_s') or 0.0)
    threshold = float(timing.get('late_threshold_s') or 0.005)
    ok = ticks > 0 and share <= settings.realtime_max_late_share and \
        worst <= settings.realtime_max_lateness_s
    result.timing = {'ticks': ticks, 'late_ticks': late, 'late_threshold_s': threshold,
                     'late_share': share, 'lateness_max_s': worst,
                     'max_late_share': settings.realtime_max_late_share,
                     'max_lateness_s': settings.realtime_max_lateness_s,
                     'within_limits': bool(ok)}
    if timing.get('source'):
        result.timing['source'] = timing['source']
    problems = []
    if not ok:
        problems.append(
            f'real time not kept: {late} of {ticks} ticks more than {threshold * 1000:g} ms '
            f'late ({share:.2%}; at most {settings.realtime_max_late_share:.2%} allowed), the '
            f'worst {worst * 1000:.1f} ms late (at most '
            f'{settings.realtime_max_lateness_s * 1000:g} ms allowed)')
    problems += _loop_problems(result, meta, settings, partial)
    if problems:
        raise NotEvaluable('; '.join(problems))


def _loop_problems(result, meta, settings, partial):
    """The governor's and the plant's part of the real-time gate (``meta['loop_timing']``:
    :func:`~kaplan_fcr_ros.evaluation.timing.loop_timing` of the run's records). A bag of a
    bench that did not write them yet (``timing`` without ``loop_records``) is gated on the
    injector alone, and scores as it did (its result unchanged)."""
    loop = meta.get('loop_timing')
    expected = bool((meta.get('timing') or {}).get('loop_records'))
    if not isinstance(loop, dict) or loop.get('plant') is None:
        if partial:
            return []
        if isinstance(loop, dict) and loop.get('error'):
            return [f'real-time timing records unusable: {loop["error"]}']
        if expected:
            return ['real-time run without the plant\'s timing record (plant/timing): cannot '
                    'tell whether the plant and the governor kept time']
        return []
    gov, plant = loop['governor'], loop['plant']
    name = (meta.get('governor') or {}).get('name') or 'the governor'
    problems = []
    p_ok = plant['ticks'] > 0 and plant['late_share'] <= settings.realtime_max_late_share \
        and (plant['lateness_max_s'] or 0.0) <= settings.realtime_max_lateness_s
    age = gov.get('age_max_s')
    latency = gov.get('latency_max_s')
    g_ok = gov['setpoints'] > 0 and age is not None and \
        age <= settings.realtime_max_setpoint_age_s and \
        (latency is None or latency <= settings.realtime_max_setpoint_latency_s)
    result.timing['plant'] = dict(plant, within_limits=bool(p_ok))
    result.timing['governor'] = dict(
        gov, name=name, max_setpoint_age_s=settings.realtime_max_setpoint_age_s,
        max_setpoint_latency_s=settings.realtime_max_setpoint_latency_s,
        within_limits=bool(g_ok))
    if not p_ok:
        worst = plant['lateness_max_s']
        problems.append(
            f'kaplan_plant did not keep real time: {plant["late_ticks"]} of {plant["ticks"]} '
            f'plant ticks more than {plant["late_threshold_s"] * 1000:g} ms late '
            f'({plant["late_share"]:.2%}), the worst '
            f'{(worst or 0.0) * 1000:.1f} ms late (at most '
            f'{settings.realtime_max_lateness_s * 1000:g} ms allowed)')
    # The plant ticks from the governor's first setpoint, and tick i is paired with
    # frequency tick i: a first setpoint later than the latency limit (plus the plant tick
    # that uses it) shifts the pairing by that many ticks.
    delay = plant.get('start_delay_s')
    start_limit = settings.realtime_max_setpoint_latency_s + DT
    if delay is not None and delay > start_limit:
        result.timing['plant']['within_limits'] = False
        problems.append(
            f'kaplan_plant started {delay * 1000:.1f} ms after the first frequency tick (at '
            f'most {start_limit * 1000:g} ms allowed): the first setpoint of {name} came that '
            f'late, so the first {int(round(delay / DT))} ticks have no plant response and '
            'pairing by tick would be off by as many')
    if not g_ok:
        if not gov['setpoints']:
            problems.append(f'{name}: no setpoint reached the plant')
        else:
            problems.append(
                f'{name} did not keep real time: a plant tick used a setpoint '
                f'{(age or 0.0) * 1000:.1f} ms old (at most '
                f'{settings.realtime_max_setpoint_age_s * 1000:g} ms allowed), setpoint '
                f'latency median {_ms(gov["latency_median_s"])}, p99 '
                f'{_ms(gov["latency_p99_s"])}, max {_ms(latency)} (at most '
                f'{settings.realtime_max_setpoint_latency_s * 1000:g} ms allowed; paired by '
                f'{gov["pairing"]}); {gov["ticks_without_fresh_setpoint"]} of '
                f'{plant["ticks"]} plant ticks without a fresh setpoint')
    return problems


def _ms(value):
    return 'n/a' if value is None else f'{value * 1000:.1f} ms'


def timing_from_stamps(stamps_ns, dt=0.01, threshold_s=0.005):
    """
    Tick lateness estimated from arrival stamps (ns) of a per-tick topic, for a real-time bag
    whose ``run/metadata`` has no ``timing`` (a run cut short): each sample's delay behind
    the earliest schedule ``offset + k * dt`` the stamps allow (a lower bound of the true
    lateness, which the transport delay adds to).
    """
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    if len(stamps) == 0:
        return None
    due = np.arange(len(stamps), dtype=np.int64) * int(round(dt * 1e9))
    behind = (stamps - due) * 1e-9
    late = behind - behind.min()
    return {'ticks': int(len(late)), 'late_threshold_s': threshold_s,
            'late_ticks': int(np.count_nonzero(late > threshold_s)),
            'late_share': float(np.mean(late > threshold_s)),
            'lateness_max_s': float(late.max()), 'source': 'bag stamps'}


def _score_into(result, t, f, p, signals, meta, settings, data, partial=False):
    """Dispatch to the scorer of the run's kind (:mod:`kaplan_fcr_ros.evaluation.by_kind`)."""
    scorer(meta.get('kind'))(result, t, f, p, signals, meta, settings, data, partial)


def score_sine_group(items, settings=None, edition=None, singles=None, mode_shift=True):
    """
    Score a product's sine-test set into one result with ``F(jw)``.

    ``items``: list of ``(t, signals, meta)``, one per period, all of one product.
    ``singles``: the periods' results of ``score_run`` with the same settings and edition,
    when the caller has them already (a programme scores every run first); else computed.
    ``mode_shift``: whether the unit shifts modes, which decides the FCR-D periods the set's
    note asks for (the sines themselves run with mode shifting blocked, so their operating
    point cannot say; :func:`~kaplan_fcr_ros.core.document.score_recordings` passes what the
    completeness check uses).
    """
    settings = settings or EvaluationSettings()
    if not items:
        raise ValueError('sine group: no periods given')
    meta0 = items[0][2]
    edition = str(edition or meta0.get('edition') or DEFAULT_EDITION)
    data = load_edition(edition)
    product = meta0.get('product')
    result = _base(dict(meta0, test=f'{product}-sine'), edition)
    result.assumptions['fme'] = settings.fme_assumption()
    rows = []
    if singles is not None and len(singles) != len(items):
        raise ValueError(f'sine group: {len(singles)} results for {len(items)} periods')
    for i, (t, signals, meta) in enumerate(items):
        if meta.get('product') != product:
            raise ValueError(f'sine group: mixes {product} and {meta.get("product")}')
        single = singles[i] if singles is not None else \
            score_run(t, signals, meta, settings, edition)
        if single.timing:  # a real-time period's gates, kept in the set (a PLC's too)
            result.timing.setdefault('periods', []).append(
                dict(single.timing, period_s=meta.get('period_s')))
        if not single.evaluable:
            result.notes += [f'{meta.get("period_s")} s: {n}' for n in single.notes]
            continue
        rows += single.sine
    rows.sort(key=lambda r: r['period_s'])
    result.sine = rows
    missing = missing_sine_periods(product, [r['period_s'] for r in rows], mode_shift, data)
    if missing:
        result.notes.append(f'periods of the edition not in this set: '
                            f'{", ".join(f"{p:g}" for p in missing)} s')
    try:
        res, info = score_sine_set(rows, product, data['limits'], data['power_system'],
                                   settings, *reduction_range(product, data))
        result.results += res
        result.reduction = {'k_red_dyn': info['k_red_dyn']}
        if info.get('k_granted', 1.0) != 1.0:
            result.reduction['k_granted'] = info['k_granted']
        result.info = info
    except NotEvaluable as exc:
        result.evaluable = False
        result.notes.append(str(exc))
    return result


