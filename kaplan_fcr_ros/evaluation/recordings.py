"""
Load recorded data for scoring: a run's bag (self-describing through ``run/metadata``) or a
CSV in the TSO exchange format (the test, capacity and, for sines, period named by the caller
or by the file name; event times found in the recorded frequency).
"""

from pathlib import Path

import numpy as np

from ..bag.reader import AmbiguousTopic, read_bag
from ..bag.tso_csv import read_tso_csv
from ..errors import InputError
from ..kinds import kind_of, names_a_set
from ..signals.catalog import parse_test
from ..topics import (FREQUENCY, GV_SETPOINT, PLANT_TIMING, RUN_STATUS, SCORED_TOPICS,
                      TICK_TIMES, real_time_ticks)
from .by_kind import detect_events
from .consistency import check_field_log
from .plausibility import apply_plausibility, frequency_flags
from .setpoints import run_setpoints, setpoint_record
from ..bag.pairing import pair_by_count  # noqa: F401 (the live evaluator imports it here)
from ..signals.editions import DEFAULT_EDITION


def is_bag(path):
    path = Path(path)
    return (path.is_dir() and (any(path.glob('*.mcap')) or (path / 'metadata.yaml').exists())) \
        or path.suffix == '.mcap'


def expand(paths):
    """Bags and CSV files named by ``paths`` (a folder of them is expanded, sorted)."""
    out = []
    for p in map(Path, paths):
        if not p.exists():
            raise ValueError(f'{p}: no such file or directory')
        if is_bag(p) or p.suffix.lower() == '.csv':
            out.append(p)
        elif p.is_dir():
            children = sorted(c for c in p.iterdir() if is_bag(c) or c.suffix.lower() == '.csv')
            if not children:
                raise ValueError(f'{p}: holds no bag and no .csv file')
            out += children
        else:
            raise ValueError(f'{p}: expected a bag directory, an .mcap file or a TSO .csv')
    return out


#: Signals a run may lack: a governor need not publish its performance modes (the plug-in
#: contract makes them optional) and field data may lack the guide-vane or flow signal.
OPTIONAL_SIGNALS = ('performance_up', 'performance_down', 'gv_position', 'flow')

#: An optional topic shorter than the frequency is still scored (cut to the common length)
#: when it is the same ticks and ends at most this long before the frequency (a crash cuts
#: every topic at about the same tick); otherwise it was not published once per tick.
OPTIONAL_CUT_S = 2.0


def load_bag(path, plausibility=None):
    """
    ``(t, signals, meta, notes)`` of a bag; time from the frequency topic.

    An optional signal (``OPTIONAL_SIGNALS``) whose topic holds no message, or not one
    message per frequency tick, is left out of ``signals`` with a note: the rest is scored
    (Requirement 13 is then marked not evaluable by the scorer). Implausible samples are
    flagged (:mod:`.plausibility`, ``plausibility`` its settings).

    Tick-stamped bags (every mode but real time and field data: sample stamps on the
    ``dt_s`` grid) are aligned by stamp, never by index: the common ticks of the topics are
    scored (a crash ends topics at different ticks: noted), and a tick missing from the
    frequency or the power inside that range is NaN, with a note naming the topic, the count
    and the time range, so the requirements that need it are not evaluable. Real-time bags
    pair samples by index (stamps are arrival times); a count mismatch is noted.
    """
    bag = read_bag(path)
    meta = bag.metadata
    if meta is None:
        raise ValueError(f'bag {path}: holds no run/metadata; import field data with '
                         '`kaplan-fcr import-csv`')
    for topic in SCORED_TOPICS.values():  # one run per bag: a topic twice is refused
        try:
            bag.find_topic(topic)
        except AmbiguousTopic as exc:
            raise ValueError(f'{exc}: a bag holds one run (a copy of a topic under another '
                             'namespace would be read as the run\'s or not at all)') from None
        except ValueError:
            pass  # absent: an optional topic, or named below
    t_ns, _f = bag.topics[bag.find_topic(FREQUENCY.name)]
    sent = len(t_ns)  # the frequency ticks the injector sent (and the recorder received)
    dt_ns = int(round((meta.get('dt_s') or 0.01) * 1e9))
    if meta.get('mode') not in ('realtime', 'field data') and len(t_ns) and \
            not np.any((t_ns - t_ns[0]) % dt_ns):
        t_ns, signals, notes = _align_by_stamp(bag, dt_ns)
    else:
        t_ns, signals, notes = _pair_by_index(bag, t_ns, meta.get('mode') == 'realtime')
    report = bag._json(RECORDER_REPORT)
    if isinstance(report, dict) and report.get('complete') is False:
        notes.append(f'recorder: {report.get("error") or "samples lost"}')
    if bag.truncated:
        notes.append('bag ends early (cut short by a crash?): scored what it holds')
    meta = dict(meta, source=str(path))
    notes = list(meta.get('import_notes') or []) + notes
    t = t_ns * 1e-9
    if meta.get('mode') == 'realtime':
        # Sample i of every per-tick topic belongs to tick i (due at i * dt, its lateness is
        # in the timing record): time is the tick's, as the live evaluator counts it, not the
        # arrival stamp. A run cut short has no timing record: estimate it from the stamps.
        from .score import timing_from_stamps
        from .timing import with_loop_timing
        if not meta.get('timing'):
            meta['timing'] = timing_from_stamps(t_ns, meta.get('dt_s') or 0.01)
        meta = with_loop_timing(meta, bag._json(TICK_TIMES.name), bag._json(PLANT_TIMING.name))
        t = np.arange(len(t_ns)) * (meta.get('dt_s') or 0.01)
    _latency_records(bag, meta)
    _setpoint_record(bag, meta, sent, signals)
    # Real time: the plant keeps its own clock (it starts with its first setpoint), so its
    # topics may hold a few samples fewer than the frequency; the run is complete when the
    # injector's ticks are all there (as the live evaluator scores it).
    incomplete = meta.get('incomplete') or _incomplete_run(
        bag, meta, sent if meta.get('mode') == 'realtime' else len(t))
    if incomplete:
        meta['incomplete'] = incomplete
    if meta.get('mode') != 'field data':
        # Recorded from our own simulated plant, not by a logger: there is no logger glitch to
        # catch, and the live evaluator scores the same samples unchecked (its verdict and
        # `score` of the bag must agree). Field data imported into a bag are checked.
        return t, signals, meta, notes
    t, signals, _lines, more, meta['plausibility'] = apply_plausibility(
        t, signals, meta, plausibility)
    return t, signals, meta, notes + more


def _setpoint_record(bag, meta, ticks, signals):
    """The governor's setpoints judged as the live evaluator judged them
    (``meta['setpoints']``, :mod:`.setpoints`): the run's own, in the order recorded."""
    try:
        _stamps, values = bag.topics[bag.find_topic(GV_SETPOINT.name)]
    except ValueError:
        return  # a bag without the governor's topic (field data imported): not judged
    plant = (bag._json(PLANT_TIMING.name) or {}) if meta.get('mode') == 'realtime' else None
    meta['setpoints'] = setpoint_record(run_setpoints(values, ticks, plant),
                                        signals.get('frequency', ()), meta)


def _latency_records(bag, meta):
    """The latency records of the bag (``meta['latency']``, evaluation/latency.py), as the
    live evaluator gated them: a PLC bridge's ``plc/io_timing`` (None when the bag has the
    bridge's topics but not its figures); a bridge that failed makes the run incomplete."""
    from ..topics import LATENCY_RECORDS, PLC_STATUS
    try:
        bag.find_topic(PLC_STATUS.name)
    except ValueError:
        return
    meta['latency'] = {name: bag._json(topic) for topic, name in LATENCY_RECORDS.items()}
    status = bag._json(PLC_STATUS.name)
    if isinstance(status, dict) and status.get('state') == 'failed':
        meta['incomplete'] = f'PLC link failed: {status.get("reason")}'


def _incomplete_run(bag, meta, ticks_recorded):
    """
    Why a bag of the graph or the runner holds an incomplete run, or None.

    A run ended by Ctrl-C, a crash or a failure leaves the injector's last ``run/status`` at
    ``running`` or ``failed`` (a finished one says ``done`` with its tick count); a bag of
    the in-process runner has no status and is complete unless its file was cut short.
    Whatever the data that remain would score, an incomplete run is never a verdict.
    """
    if meta.get('mode') == 'field data':
        return None
    status = bag._json(RUN_STATUS.name)
    if isinstance(status, dict):
        state, ticks = status.get('state'), status.get('ticks')
        of = f' of {ticks}' if isinstance(ticks, int) else ''
        if state != 'done':
            return (f'run incomplete: its last run/status is {state!r} ({ticks_recorded}{of} '
                    'ticks recorded): an interrupted or failed run is not scored')
        if isinstance(ticks, int) and ticks_recorded + 1 < ticks:
            return (f'run incomplete: {ticks_recorded} of {ticks} ticks recorded')
        return None
    if bag.truncated:
        return 'run incomplete: the bag ends early (cut short by a crash?)'
    return None


#: Topic of the recorder's end-of-run report in a bag (JSON; see ``ros/recorder.py``).
RECORDER_REPORT = 'recorder/report'


def _ranges(ticks_missing, dt_ns):
    """``'n ticks (t = a-b s, ...)'`` for sorted missing tick stamps (ns)."""
    runs, start = [], 0
    for i in range(1, len(ticks_missing) + 1):
        if i == len(ticks_missing) or ticks_missing[i] - ticks_missing[i - 1] != dt_ns:
            runs.append((ticks_missing[start], ticks_missing[i - 1]))
            start = i
    shown = ', '.join(f'{a * 1e-9:.2f}-{b * 1e-9:.2f} s' for a, b in runs[:5])
    more = f' and {len(runs) - 5} more gaps' if len(runs) > 5 else ''
    n = len(ticks_missing)
    return f'{n} tick{"s" if n != 1 else ""} missing (t = {shown}{more})'


def _align_by_stamp(bag, dt_ns):
    """Signals of a tick-stamped bag on the common tick grid of its topics (see load_bag)."""
    present = {}
    for key, topic in SCORED_TOPICS.items():
        try:
            present[key] = (topic, *bag.topics[bag.find_topic(topic)])
        except ValueError:
            continue  # an optional topic the bag does not have
    notes = []
    required = [k for k in present if k not in OPTIONAL_SIGNALS]
    start = max(present[k][1][0] for k in required if len(present[k][1]))
    ends = {k: int(present[k][1][-1]) for k in required if len(present[k][1])}
    end = min(ends.values())
    if len(ends) < len(required):
        end = start - dt_ns  # a required topic without any message: nothing to score
    grid = np.arange(start, end + 1, dt_ns, dtype=np.int64)
    for k, last in ends.items():
        if last > end:
            topic, stamps = present[k][0], present[k][1]
            notes.append(f'{topic}: ends at t = {last * 1e-9:.2f} s, another scored topic at '
                         f'{end * 1e-9:.2f} s ({int(np.count_nonzero(stamps > end))} samples '
                         f'after it); scoring the common {len(grid)} ticks')
    signals = {}
    for key, (topic, stamps, values) in present.items():
        on_grid = (stamps >= start) & (stamps <= end)
        idx = (stamps[on_grid] - start) // dt_ns
        have = np.zeros(len(grid), dtype=bool)
        have[idx] = True
        missing = grid[~have]
        if key in OPTIONAL_SIGNALS:
            cut = len(stamps) and (end - stamps[-1]) * 1e-9 <= OPTIONAL_CUT_S
            inner = missing[missing <= stamps[-1]] if len(stamps) else missing
            if not len(stamps) or len(inner) or not cut:
                if len(stamps):
                    notes.append(f'{topic}: {len(stamps)} messages for {len(grid)} frequency '
                                 'ticks (expected one per tick): not scored')
                continue
            if len(missing):
                grid_end = int(stamps[-1])
                # shorter than the common part by a crash (at most OPTIONAL_CUT_S): cut there
                keep = grid <= grid_end
                grid, end = grid[keep], grid_end
                for k in signals:
                    signals[k] = signals[k][keep]
                have = have[keep]
        out = np.full(len(grid), np.nan) if values.dtype != bool else \
            np.zeros(len(grid), dtype=bool)
        out[idx[idx < len(grid)]] = values[on_grid][idx < len(grid)]
        if not have.all():
            notes.append(f'{topic}: {_ranges(grid[~have], dt_ns)} inside the run (samples '
                         'lost): the requirements that need them are not evaluable')
        signals[key] = out
    return grid, signals, notes


def _pair_by_index(bag, t_ns, realtime):
    """Signals paired by sample index (real-time and field-data bags): counts are checked."""
    present = {}
    for key, topic in SCORED_TOPICS.items():
        try:
            present[key] = bag.topics[bag.find_topic(topic)]
        except ValueError:
            continue  # an optional topic the bag does not have
    if realtime:
        ticks_run, skip = real_time_ticks(bag._json(TICK_TIMES.name),
                                          bag._json(PLANT_TIMING.name))
        n, signals, notes = pair_by_count({k: v for k, (_s, v) in present.items()},
                                          ticks_run, skip)
        return t_ns[:n], signals, notes
    signals, notes = {}, []
    for key, (stamps, values) in present.items():
        topic = SCORED_TOPICS[key]
        if key in OPTIONAL_SIGNALS and not len(stamps):
            continue  # a topic the governor does not publish (its performance modes)
        if key in OPTIONAL_SIGNALS and len(t_ns) and len(stamps) != len(t_ns):
            n = min(len(stamps), len(t_ns))
            same_ticks = n > 0 and np.array_equal(stamps[:n], t_ns[:n])
            if not same_ticks or (t_ns[-1] - stamps[n - 1]) * 1e-9 > OPTIONAL_CUT_S:
                if len(stamps):
                    notes.append(f'{topic}: {len(stamps)} messages for {len(t_ns)} frequency '
                                 'ticks (expected one per tick): not scored')
                continue
        if len(stamps) != len(t_ns) or not np.array_equal(stamps, t_ns):
            common = min(len(stamps), len(t_ns))
            if key in ('frequency', 'power_mw'):
                notes.append(f'{topic}: {len(stamps)} samples, frequency has {len(t_ns)}; '
                             f'scoring the first {common}')
            t_ns, values = t_ns[:common], values[:common]
            for k in signals:
                signals[k] = signals[k][:common]
        signals[key] = values
    return t_ns, signals, notes


def _test_from_name(log):
    kind = log.test_type.lower()
    product = log.product
    if not product:
        return None
    if 'step' in kind:
        return 'fcr-n-step'
    if 'ramp' in kind:
        return f'{product}-ramp'
    if 'sin' in kind and log.period_s:
        return f'{product}-sine:{log.period_s:g}'
    return None


def csv_signals(log):
    """Signals of a TSO log (``ApplFreqSig`` preferred for the frequency)."""
    freq = None
    for name in ('ApplFreqSig', 'GridFreq'):
        if name in log.columns and np.isfinite(log.columns[name]).any():
            freq = log.columns[name]
            break
    if freq is None:
        raise InputError(f'{log.path}: no ApplFreqSig or GridFreq column with values')
    signals = {'frequency': freq, 'power_mw': log.column('InsAcPow')}
    for key, name in (('performance_up', 'PerfModeUp'), ('performance_down', 'PerfModeDown')):
        if name in log.columns and np.isfinite(log.columns[name]).all():
            signals[key] = log.columns[name] > 0.5
    if 'GuideVane' in log.columns and np.isfinite(log.columns['GuideVane']).all() \
            and log.units.get('GuideVane', '%') == '%':
        signals['gv_position'] = log.columns['GuideVane'] / 100.0
    return signals


def csv_metadata(log, t, signals, test=None, capacity_mw=None, period_s=None,
                 fcr_n_capacity_mw=None, edition=DEFAULT_EDITION):
    """Run metadata for a TSO log; event times found in the frequency."""
    name = test or _test_from_name(log)
    if name is None:
        raise InputError(f'{log.path}: cannot tell the test from the file name; give --test')
    if names_a_set(name):
        # A sine test named without its period: the period comes from --period, else from
        # the file's name and headers (Sine40, DateTime40).
        period = period_s or log.period_s
        if not period:
            raise InputError(f'{log.path}: --test {name} without a period, and neither the '
                             'file name nor the headers carry one (e.g. Sine40, DateTime40); '
                             f'give --test {name}:PERIOD or --period S')
        name = f'{name}:{period:g}'
    spec = parse_test(name)
    periodic = kind_of(spec).periodic
    if periodic and period_s:
        spec = parse_test(f'{spec.product}-sine:{period_s:g}')
    if periodic and log.period_s and abs(spec.period_s - log.period_s) > 1e-6:
        raise InputError(f'{log.path}: test {spec.name} has a period of {spec.period_s:g} s, '
                         f'but the file name or headers say {log.period_s:g} s')
    if capacity_mw is None:
        raise InputError(f'{log.path}: give --capacity MW (the unit\'s dP_theo for this test)')
    events = {'kind': spec.kind}
    events.update(detect_events(spec, t, signals['frequency'], edition))
    return {'test': spec.name, 'kind': spec.kind, 'product': spec.product,
            'direction': spec.direction, 'period_s': spec.period_s or None,
            'edition': str(edition), 'capacity_mw': float(capacity_mw),
            'fcr_n_capacity_mw': fcr_n_capacity_mw, 'events': events,
            'operating_point': {}, 'source': str(log.path), 'mode': 'field data',
            'start_utc': log.start.isoformat()}


def load_csv(path, test=None, capacity_mw=None, period_s=None, fcr_n_capacity_mw=None,
             edition=DEFAULT_EDITION, power_unit=None, timezone=None, plausibility=None):
    """
    ``(t, signals, meta, notes)`` of a TSO CSV file (``power_unit``, ``timezone``: see
    :func:`~kaplan_fcr_ros.bag.tso_csv.read_tso_csv`); implausible samples flagged with
    their CSV line (:mod:`.plausibility`). Every problem of the file is an InputError.
    """
    log = read_tso_csv(path, power_unit=power_unit, tz=timezone)
    signals = csv_signals(log)
    try:
        product = parse_test(test).product if test else log.product
    except ValueError:
        product = log.product
    pre = {'capacity_mw': capacity_mw, 'fcr_n_capacity_mw': fcr_n_capacity_mw,
           'product': product, 'mode': 'field data'}
    t, clean, _lines, notes, report = apply_plausibility(log.t, signals, pre, plausibility,
                                                         log.lines, field_data=True)
    # Events are found in the frequency without its implausible samples, whatever is done
    # with them (a glitch must not mislead the event detection either).
    odd = frequency_flags(log.t, signals['frequency'], plausibility)
    keep = np.ones(len(log.t), dtype=bool)
    keep[odd] = False
    if len(odd) > len(keep) // 2:
        i = int(odd[0])
        raise InputError(f'{path}, line {int(log.lines[i])}: {len(odd)} of {len(keep)} '
                         f'frequency samples outside 45-55 Hz (first: '
                         f'{signals["frequency"][i]:g}): expected the frequency in Hz')
    try:
        meta = csv_metadata(log, log.t[keep], {'frequency': signals['frequency'][keep]}, test,
                            capacity_mw, period_s, fcr_n_capacity_mw, edition)
    except InputError:
        raise
    except (ValueError, ArithmeticError, IndexError) as exc:
        raise InputError(f'{path}: {exc}') from None
    meta['plausibility'] = report
    consistency = field_log_consistency(log, signals, meta)
    return t, clean, meta, log.notes + notes + consistency['notes']


def field_log_consistency(log, signals, meta):
    """The consistency report of a TSO log (:mod:`.consistency`: causality, sampling interval
    against the file name, ramp rates against the edition), stored as ``meta['consistency']``
    (the scorer marks the test not evaluable when it gives a reason). Every path that reads a
    field log calls it: ``score`` (:func:`load_csv`), campaigns and ``identify``."""
    from ..bag.tso_csv import name_fields
    report = check_field_log(log.t, signals, meta, log.lines, name_fields(log.path)[1])
    meta['consistency'] = report
    return report


def load_recording(path, **csv_options):
    """A bag or a TSO CSV as ``(t, signals, meta, notes)``."""
    path = Path(path)
    if path.suffix.lower() == '.csv':
        return load_csv(path, **csv_options)
    return load_bag(path, plausibility=csv_options.get('plausibility'))


def import_csv(path, out, **csv_options):
    """
    Convert a TSO CSV file to a bag at ``out`` (the file's own sample times), with a
    ``run/metadata`` record holding the test, capacity and the event times found.
    """
    import json

    from ..bag import cdr
    from ..bag.writer import BagWriter
    from ..topics import (FREQUENCY, GV_POSITION, PERF_DOWN, PERF_UP, POWER, RUN_METADATA,
                          absolute, qos_profile)
    t, signals, meta, notes = load_csv(path, **csv_options)
    if not meta['plausibility']['excluded']:  # flagged samples are judged again on scoring
        notes = [n for n in notes if not n.startswith('implausible:')]
    meta = dict(meta, import_notes=notes)
    meta.pop('plausibility', None)
    if not (meta.get('consistency') or {}).get('not_evaluable'):
        meta.pop('consistency', None)  # an inconsistent log stays not evaluable as a bag
    stamps = np.rint((t - t[0]) * 1e9).astype(np.int64)
    topics = (FREQUENCY, POWER, GV_POSITION, PERF_UP, PERF_DOWN)
    with BagWriter(out) as bag:
        name = absolute(RUN_METADATA.name)
        bag.add_topic(name, RUN_METADATA.msgtype, qos_profile(RUN_METADATA))
        bag.write(name, 0, cdr.encode_string(json.dumps(meta)))
        columns = []
        for topic in topics:
            if topic.key not in signals:
                continue
            name = absolute(topic.name)
            bag.add_topic(name, topic.msgtype, qos_profile(topic))
            columns.append((name, stamps, cdr.encode_batch(topic.msgtype, signals[topic.key])))
        bag.write_columns(columns)  # the file's times increase (read_tso_csv checks)
    return Path(out)
