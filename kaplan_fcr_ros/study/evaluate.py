"""
Evaluate parameter sets: every test of every set as lanes of batched ``simulate`` calls,
scored as ``prequal`` scores them, one table row per set.

The scoring is the programme's own (:mod:`kaplan_fcr_ros.prequal.programme`): requests from
``build_requests``, ``score_run`` per run as soon as its batch is simulated (only its result
is kept, so memory is bounded by one batch, ``max_lane_steps``, whatever the number of sets),
then per set the results core: the runs as Recordings carrying their scores through
``score_recordings`` (the sine periods of an entry into one ``F(jw)``) and ``build_document``
(without the diagnosis), so that a sweep's rows, summaries and verdicts are prequal's.

Row columns (docs: README, "Studies"): ``set``; the set's values under their dotted keys;
``passed``, ``evaluable``, ``min_margin`` and ``min_margin_at``; per product
``PRODUCT.prequalified``, ``.status`` (``core/summary.py``), ``.k_red_ss``, ``.k_red_dyn``, ``.capacity_mw``; per test ``LABEL.``
followed by each requirement row's quantity (its value), ``QUANTITY.margin``, ``R<req>.passed``
per requirement, ``passed``, ``evaluable`` and the reduction factors. ``LABEL`` is the test
name for a sine set (``fcr-n-sine``) and the test with its operating point otherwise
(``fcr-d-up-ramp_Y0.45_Ep0.04``, ``_EpN0.04`` with FCR-N beside it, ``_endurance``); a label
that would repeat gets the entry's id appended.
"""

import math
from dataclasses import replace
from pathlib import Path

from ..core.document import build_document, score_recordings
from ..core.recording import Recording
from ..evaluation.score import score_run
from ..evaluation.settings import EvaluationSettings
from ..kinds import kind_of, names_a_set
from ..prequal.programme import bag_dir_name, build_requests
from ..signals.editions import DEFAULT_EDITION
from ..sim.runner import MAX_LANE_STEPS, operating_point_for, simulate_batched
from .spec import check_tests

#: Signals scoring needs: frequency and power; the performance modes for FCR-D ramps (13).
SCORING_SIGNALS = ('frequency', 'power_mw')
MODE_SIGNALS = ('performance_up', 'performance_down')
# Most lane-steps in one ``simulate`` call: sim.runner.MAX_LANE_STEPS (the one batching rule).
# The call holds its frequency input and each recorded signal at 8 bytes a lane-step, and the
# lanes' copies of them at its end: about 5 x 8 x that many bytes at its peak for sine tests
# (0.3 GB), 7 x for ramps (0.45 GB).


def _g(value):
    return f'{float(value):g}'


def column_labels(entries):
    """Readable, unique column prefixes of programme entries (see the module docstring)."""
    labels = []
    for e in entries:
        if names_a_set(e['test']):
            labels.append(e['test'])
            continue
        label = f'{e["test"]}_Y{_g(e["initial_gv"])}_Ep{_g(e["droop"])}'
        if e.get('fcr_n_droop'):
            label += f'_EpN{_g(e["fcr_n_droop"])}'
        if e.get('endurance'):
            label += '_endurance'
        labels.append(label)
    out = []
    for i, (label, e) in enumerate(zip(labels, entries)):
        if labels.count(label) > 1 and names_a_set(e['test']):
            label = f'{label}_Y{_g(e["initial_gv"])}_Ep{_g(e["droop"])}'
        out.append(label)
    return [f'{label}_{e["id"]}' if out.count(label) > 1 else label
            for label, e in zip(out, entries)]


def requirement_key(requirement):
    """``R8`` for Requirement 8, ``R1b``; unnumbered rules keep their name (``drop-back``)."""
    requirement = str(requirement)
    return f'R{requirement}' if requirement[:1].isdigit() else requirement


def _value(x):
    """A table cell: None, bool, float or text (NaN is None: no value)."""
    if x is None or isinstance(x, (bool, str)):
        return x
    try:
        number = float(x)
    except (TypeError, ValueError):
        return str(x)
    return number if math.isfinite(number) or math.isinf(number) else None


def flatten_test(label, result, row):
    """Add one test's (or sine set's) columns to ``row``; returns its checked margins."""
    row[f'{label}.passed'] = result.passed
    row[f'{label}.evaluable'] = bool(result.evaluable)
    quantities = [r.quantity for r in result.results]
    verdicts, margins = {}, []
    for r in result.results:
        name = r.quantity if quantities.count(r.quantity) == 1 else \
            f'{requirement_key(r.requirement)}.{r.quantity}'
        row[f'{label}.{name}'] = _value(r.value)
        if r.limit is not None or r.margin is not None:
            row[f'{label}.{name}.margin'] = _value(r.margin)
        key = requirement_key(r.requirement)
        verdicts.setdefault(key, None)
        if r.passed is not None:
            verdicts[key] = bool(r.passed) and verdicts[key] is not False
            if _value(r.margin) is not None:
                margins.append((float(r.margin), f'{label}.{name}.margin'))
    for key, verdict in verdicts.items():
        row[f'{label}.{key}.passed'] = verdict
    for key, value in result.reduction.items():
        row[f'{label}.{key}'] = _value(value)
    return margins


def make_row(values, labels, results, summary, index=None):
    """One table row from a set's values, its test results (entry order) and summary."""
    row = {} if index is None else {'set': index}
    row.update(values)
    verdicts = [r.passed for r in results]
    row['passed'] = bool(all(v is not False for v in verdicts) and True in verdicts)
    row['evaluable'] = all(r.evaluable for r in results)
    row['min_margin'] = None
    row['min_margin_at'] = None
    for product, s in summary.items():
        row[f'{product}.prequalified'] = s['prequalified']
        row[f'{product}.status'] = s.get('status')
        row[f'{product}.k_red_ss'] = _value(s['k_red_ss'])
        row[f'{product}.k_red_dyn'] = _value(s['k_red_dyn'])
        row[f'{product}.capacity_mw'] = _value(s['prequalified_capacity_mw'])
    margins = []
    for label, result in zip(labels, results):
        margins += flatten_test(label, result, row)
    if margins:
        row['min_margin'], row['min_margin_at'] = min(margins)
    return row


def _lane_request(template, entry, unit):
    """
    ``template`` (a request of ``build_requests``) for another unit: what ``make_request``
    would build, sharing the template's signal (a test's signal depends on the test, the
    edition and the operating point's droops, not on the unit), so that a batch does not
    hold one copy of it per lane.
    """
    op = operating_point_for(template.test, float(entry['initial_gv']), float(entry['droop']),
                             entry.get('fcr_n_droop'), unit)
    return replace(template, unit=unit, op=op)


def evaluate_sets(unit, sets, tests, edition=DEFAULT_EDITION, t_fme=None, keep_results=False,
                  *, settings=None, first_index=0, bags=None, max_lane_steps=MAX_LANE_STEPS,
                  progress=None):
    """
    Run and score every test of every parameter set; one row per set.

    Parameters
    ----------
    unit : UnitConfig
        The base unit; each set's values are applied with ``UnitConfig.with_overrides``.
    sets : list of dict
        Dotted unit key -> value, one mapping per set.
    tests : list of dict
        Programme entries (``test``, ``initial_gv``, ``droop``, optional ``fcr_n_droop``,
        ``endurance``, ``periods`` for sine tests), checked as a programme file is.
    edition : str
    t_fme : float or None
        ``T_FME`` of sine scoring (s); None keeps ``settings``' (default 1 s).
    keep_results : bool
        Also return each set's results document (the tests' results JSON and the summary).
    settings : EvaluationSettings, optional
    first_index : int
        Index of the first set (the ``set`` column, bag folders).
    bags : path, optional
        Write every run's bag under ``bags/set_NNNNNN/`` (all signals are then recorded).
    max_lane_steps : int
        Most lanes x steps of one ``simulate`` call (bounds memory).
    progress : callable, optional
        ``progress(done, total)`` in lane-steps, after each batch.

    Returns
    -------
    list of dict (rows, in the order of ``sets``), or ``(rows, documents)`` with
    ``keep_results``.

    Notes
    -----
    Lanes are batched by ``sim.runner.simulate_batched`` (lanes of one ``batch_key``, the
    characteristic and head, at most ``max_lane_steps`` lane-steps per call; each lane runs
    to its own length in the compiled core). A lane's result does not depend on the lanes
    beside it (``simulate``), so the rows do not depend on how the sets are split into calls
    or chunks.
    """
    entries = check_tests(list(tests))
    settings = settings or EvaluationSettings()
    if t_fme is not None:
        settings = settings.with_(t_fme_s=float(t_fme))
    edition = str(edition)
    labels = column_labels(entries)
    units = [unit.with_overrides(values) if values else unit for values in sets]
    if not units:
        return ([], []) if keep_results else []
    templates = build_requests(entries, unit, edition)
    ramps = [kind_of(r.test).mode_signals for _e, r in templates]
    lengths = [len(r.signal.f) for _e, r in templates]
    total = sum(lengths) * len(units)
    done = 0
    scored = [[None] * len(templates) for _u in units]
    # The ramps with their mode signals (Requirement 13), the rest without; each through
    # the one batching rule (sim.runner.simulate_batched), scored as each batch is done.
    for with_modes in (True, False):
        lanes = [(i, j) for i in range(len(units)) for j in range(len(templates))
                 if ramps[j] is with_modes]
        if not lanes:
            continue
        requests = [_lane_request(templates[j][1], templates[j][0], units[i])
                    for i, j in lanes]
        record = None if bags is not None else \
            SCORING_SIGNALS + (MODE_SIGNALS if with_modes else ())
        for batch, results in simulate_batched(requests, max_lane_steps, record=record):
            for k, result in zip(batch, results):
                i, j = lanes[k]
                score = score_run(result.t, result.signals, result.metadata, settings, edition)
                if bags is not None:
                    from ..bag.writer import write_run
                    entry, request = templates[j]
                    path = Path(bags) / f'set_{first_index + i:06d}' / \
                        bag_dir_name(entry, request)
                    write_run(path, result, results=score.to_dict())
                score.info = {}  # plot data: not needed here
                scored[i][j] = (result.metadata, score)
                requests[k] = None  # its unit and operating point are no longer needed
            done += sum(lengths[lanes[k][1]] for k in batch)
            del results
            if progress is not None:
                progress(done, total)
    rows, documents = [], []
    for i, values in enumerate(sets):
        # The set's runs as Recordings that carry their scores (no signals are kept), scored
        # into tests and sine sets and summarised by the results core, as prequal does.
        recordings = []
        for j, (entry, request) in enumerate(templates):
            meta, score = scored[i][j]
            recordings.append(Recording(None, None, meta, id=entry['id'],
                                        group=entry['id'] if kind_of(request.test).grouped
                                        else '', result=score))
        scored[i] = None
        singles, groups, _members = score_recordings(recordings, settings, edition,
                                                     unit=units[i])
        for group in groups:
            group.info = {}  # plot data: not needed here
        by_id = {str(r.id): r for r in singles + groups}
        results = [by_id[str(e['id'])] for e in entries]
        for r, label in zip(results, labels):
            r.extra = dict(r.extra, label=label)
        document = build_document(singles, groups, edition, settings, unit=units[i],
                                  head={'set': first_index + i, 'parameters': dict(values)},
                                  diagnosis=False)
        rows.append(make_row(values, labels, results, document['summary'], first_index + i))
        if keep_results:
            documents.append(document)
    return (rows, documents) if keep_results else rows
