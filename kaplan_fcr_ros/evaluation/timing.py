"""
Timing of the governor and the plant in a real-time run, from the records the graph writes
(pure: no rclpy). One function, :func:`loop_timing`, turns them into the figures the
real-time gate judges (:func:`~kaplan_fcr_ros.evaluation.score.check_timing`); the live
evaluator and ``score`` of the bag call it on the same two records, so they agree.

The records, each a latched JSON message recorded in the bag:

- ``fcr/tick_times`` (the injector): ``epoch_s`` (``time.monotonic()`` at its first tick) and
  ``sent_us``, per tick the microseconds from that epoch at which the frequency left;
- ``plant/timing`` (the plant): ``epoch_s`` (its own monotonic epoch), ``setpoint_us`` (per
  setpoint received, its arrival), ``echo`` (per setpoint, the tick id the governor echoed on
  ``governor/tick``, or -1), ``tick_due_us`` / ``tick_us`` (per plant tick that had a
  setpoint, when it was due and when it ran) and ``used`` (per plant tick, the index of the
  setpoint it used: the latest received by then). ``time.monotonic()`` is one clock for every
  process of the machine (``CLOCK_MONOTONIC``), so the two records compare.

The rule of the real-time mode: each plant tick uses the latest setpoint received by the
time it runs. A setpoint's latency is its arrival at the plant minus the time its frequency
tick left the injector: the tick it echoed, or, from a governor that echoes nothing, the
latest tick sent before it arrived (arrival order, said in ``pairing``). Its age at use is
the plant tick's time minus its arrival.
"""

import numbers

import numpy as np

from ..topics import plant_ticks_before_run

#: Result keys of the governor and plant parts (everything else is counts or text).
PAIRING_ECHO, PAIRING_ARRIVAL = 'tick id', 'arrival order'


def _stats(values):
    values = np.asarray(values, dtype=float)
    if not len(values):
        return {'median_s': None, 'p99_s': None, 'max_s': None}
    return {'median_s': float(np.median(values)), 'p99_s': float(np.percentile(values, 99)),
            'max_s': float(values.max())}


def _array(record, key, dtype=np.int64):
    return np.asarray(record.get(key) or [], dtype=dtype)


def record_problem(ticks, plant):
    """What is wrong with the two timing records (``fcr/tick_times``, ``plant/timing``),
    naming the field, or None: numbers where numbers belong, integer lists, the stamps rising,
    one entry per plant tick in ``tick_due_us``, ``tick_us`` and ``used``, and an ``echo`` per
    setpoint when there is one (a doctored bag is refused here, not in numpy)."""
    def ints(record, name, key, rising=False):
        values = record.get(key, [])
        if not isinstance(values, list) or not all(
                isinstance(v, numbers.Integral) and not isinstance(v, bool) for v in values):
            return f'{name} "{key}": expected a list of integers'
        if rising and any(b < a for a, b in zip(values, values[1:])):
            return f'{name} "{key}": expected rising values'
        return None
    for name, record in (('fcr/tick_times', ticks), ('plant/timing', plant)):
        epoch = record.get('epoch_s', 0.0)
        if isinstance(epoch, bool) or not isinstance(epoch, numbers.Real) or \
                not np.isfinite(epoch):
            return f'{name} "epoch_s": {epoch!r}, expected a number'
    problems = [ints(ticks, 'fcr/tick_times', 'sent_us', rising=True),
                ints(plant, 'plant/timing', 'setpoint_us', rising=True),
                ints(plant, 'plant/timing', 'tick_us', rising=True),
                ints(plant, 'plant/timing', 'tick_due_us'), ints(plant, 'plant/timing', 'used'),
                ints(plant, 'plant/timing', 'echo')]
    problem = next((p for p in problems if p), None)
    if problem:
        return problem
    n_ticks = len(plant.get('tick_us') or [])
    for key in ('tick_due_us', 'used'):
        if len(plant.get(key) or []) != n_ticks:
            return (f'plant/timing "{key}": {len(plant.get(key) or [])} entries for {n_ticks} '
                    'plant ticks (expected one per tick)')
    echo, n_set = plant.get('echo') or [], len(plant.get('setpoint_us') or [])
    if echo and len(echo) != n_set:
        return (f'plant/timing "echo": {len(echo)} entries for {n_set} setpoints (expected one '
                'per setpoint)')
    return None


def loop_timing(ticks, plant, late_threshold_s=0.005):
    """
    ``{'governor': {...}, 'plant': {...}}`` of a real-time run's records (see the module
    docstring); ``plant`` None gives ``{'plant': None, 'governor': None}`` (no record).

    governor: ``setpoints``, ``ticks`` (frequency ticks sent), ``pairing``, latency
    ``latency_median_s`` / ``latency_p99_s`` / ``latency_max_s``, ``before_first_tick``
    (setpoints that arrived before the first frequency), ``duplicates`` (setpoints beyond one
    per tick: the same echoed tick id again, or, without echo, a second setpoint inside one
    tick's interval), ``ticks_without_fresh_setpoint`` (plant ticks that reused the setpoint
    of the tick before), ``age_median_s`` / ``age_p99_s`` / ``age_max_s``, ``last_setpoint_s``.
    plant: ``ticks``, ``late_ticks`` (more than ``late_threshold_s``), ``late_share``,
    ``lateness_max_s``, ``lateness_p99_s``, ``late_threshold_s``, ``start_delay_s`` (its first
    tick of the run after the first frequency left; None without one), ``ticks_before_run``
    (ticks it ran before the first frequency: their outputs are not scored).
    """
    if not isinstance(plant, dict) or not isinstance(ticks, dict):
        return {'governor': None, 'plant': None}
    error = record_problem(ticks, plant)
    if error:
        return {'governor': None, 'plant': None, 'error': error}
    sent = float(ticks.get('epoch_s') or 0.0) + _array(ticks, 'sent_us') * 1e-6
    epoch = float(plant.get('epoch_s') or 0.0)
    arrived = epoch + _array(plant, 'setpoint_us') * 1e-6
    echo = _array(plant, 'echo')
    due = epoch + _array(plant, 'tick_due_us') * 1e-6
    ran = epoch + _array(plant, 'tick_us') * 1e-6
    used = _array(plant, 'used')
    before_run = 0
    start_delay = None
    if len(sent) and len(ran):
        # The run's ticks only: the plant ticks from its first setpoint (an own-clock governor
        # may publish before the first frequency) until it is stopped after the last one.
        dt = float(ticks.get('dt_s') or 0.01)
        before_run = plant_ticks_before_run(ticks, plant)
        keep = (ran >= sent[0]) & (ran <= sent[-1] + dt)
        due, ran, used = due[keep], ran[keep], used[keep]
        # Its first tick of the run: later than one tick after the first frequency means
        # the governor's first setpoint came late (tick i is paired with frequency tick i).
        start_delay = float(ran[0] - sent[0]) if len(ran) else None
    n_set = len(arrived)
    echoed = n_set > 0 and len(echo) == n_set and bool(np.all(echo >= 0))
    if echoed:
        paired = np.where(echo < len(sent), echo, -1)
    else:
        paired = np.searchsorted(sent, arrived, side='right') - 1
    ok = paired >= 0
    latency = arrived[ok] - sent[paired[ok]]
    if echoed:
        _ids, counts = np.unique(echo, return_counts=True)
        duplicates = int(np.sum(counts - 1))
    else:
        _ids, counts = np.unique(paired[ok], return_counts=True)
        duplicates = int(np.sum(counts - 1))
    lat = _stats(latency)
    n_ticks = len(ran)
    valid = (used >= 0) & (used < n_set) if n_ticks else np.zeros(0, dtype=bool)
    age = ran[valid] - arrived[used[valid]] if n_ticks else np.zeros(0)
    stale = int(np.count_nonzero(np.diff(used) == 0)) if n_ticks > 1 else 0
    ag = _stats(age)
    governor = {
        'setpoints': int(n_set), 'ticks': int(len(sent)),
        'pairing': PAIRING_ECHO if echoed else PAIRING_ARRIVAL,
        'latency_median_s': lat['median_s'], 'latency_p99_s': lat['p99_s'],
        'latency_max_s': lat['max_s'],
        'before_first_tick': int(np.count_nonzero(~ok)),
        'duplicates': duplicates,
        'ticks_without_fresh_setpoint': stale,
        'age_median_s': ag['median_s'], 'age_p99_s': ag['p99_s'], 'age_max_s': ag['max_s'],
        'last_setpoint_s': float(arrived[-1] - sent[0]) if n_set and len(sent) else None,
    }
    lateness = ran - due
    late = int(np.count_nonzero(lateness > late_threshold_s))
    plant_part = {
        'ticks': int(n_ticks), 'late_threshold_s': float(late_threshold_s),
        'late_ticks': late, 'late_share': float(late / n_ticks) if n_ticks else 1.0,
        'lateness_max_s': float(lateness.max()) if n_ticks else None,
        'lateness_p99_s': float(np.percentile(lateness, 99)) if n_ticks else None,
        'start_delay_s': start_delay, 'ticks_before_run': before_run,
    }
    return {'governor': governor, 'plant': plant_part}


__all__ = ['loop_timing', 'record_problem', 'PAIRING_ECHO', 'PAIRING_ARRIVAL']


def with_loop_timing(meta, tick_times, plant_timing):
    """``meta`` of a real-time run with ``loop_timing`` from its two records (others as is):
    the live evaluator and ``load_bag`` both call it, so the gate sees the same figures."""
    if meta.get('mode') != 'realtime':
        return meta
    threshold = float((meta.get('timing') or {}).get('late_threshold_s') or 0.005)
    return dict(meta, loop_timing=loop_timing(tick_times, plant_timing, threshold))
