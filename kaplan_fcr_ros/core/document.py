"""
Recordings into one results document: the two steps every verdict goes through.

1. :func:`score_recordings`: every Recording scored (``score_run``), the periods of a sine
   set combined into one ``F(jw)`` (``score_sine_group``). A set is the recordings of one
   product with the same ``group`` (a programme entry; '' for a campaign's or ``score``'s
   files, which group by product). A set is always scored as a set: one period alone is
   not evaluable for Requirements 8 and 9, whichever way it was reached.
2. :func:`build_document`: the results document (``results.json``): tests, summary per
   product (:mod:`~kaplan_fcr_ros.core.summary`: verdicts, reduction factors, capacity,
   completeness, status), the completeness statement, the diagnosis and the provenance.

:func:`~kaplan_fcr_ros.core.status.document_exit_code` is the exit code of a document.
"""

from ..evaluation.results import TestResult
from ..evaluation.score import score_run, score_sine_group
from ..evaluation.settings import EvaluationSettings
from ..signals.editions import DEFAULT_EDITION
from .completeness import document_completeness, unit_mode_shift
from .diagnosis import diagnose
from .status import document_exit_code  # noqa: F401 (the exit code of a document)
from .summary import summarise


def _not_evaluable(rec, edition):
    meta = rec.metadata
    return TestResult(meta['test'], meta.get('product', ''), meta.get('direction', ''),
                      str(edition), meta.get('operating_point') or {}, meta.get('capacity_mw'),
                      evaluable=False, notes=[meta['not_evaluable']],
                      source=str(rec.path or meta.get('source') or ''))


def _period(rec):
    return float(rec.metadata.get('period_s') or 0.0)


def score_recordings(recordings, settings=None, edition=None, lone_periods_as_runs=False,
                     unit=None):
    """
    Score Recordings into the tests scored one by one and the sine sets.

    Parameters
    ----------
    recordings : list of Recording
    settings : EvaluationSettings, optional
    edition : str, optional
        Overrides each recording's own edition.
    lone_periods_as_runs : bool
        A product's only sine period stays that period's own result (``score`` of files
        named alone: what the evaluator node gives live for one run); a document
        (programme, campaign) always scores a set, and one period is then not evaluable for
        Requirements 8 and 9.
    unit : UnitConfig, optional
        The unit the recordings are of, as given to :func:`build_document`: whether it
        shifts modes decides the FCR-D periods a sine set's note asks for, by the rule of the
        completeness check (:func:`~kaplan_fcr_ros.core.completeness.unit_mode_shift`).

    Returns
    -------
    ``(singles, sets, members)``: TestResults in the recordings' order (each with its
    recording's ``id``, ``extra`` and reading notes), the sine sets in the order their first
    period came, and ``members``, for each of ``singles + sets`` in that order, the
    recordings it was scored from (a single's one, a set's by period). Every recording's own
    score is left in its ``result`` (a sine period's too).
    """
    settings = settings or EvaluationSettings()
    singles, members, groups = [], [], {}
    for rec in recordings:
        if rec.metadata.get('not_evaluable'):
            result = _not_evaluable(rec, edition or rec.metadata.get('edition') or
                                    DEFAULT_EDITION)
        elif rec.result is not None:
            result = rec.result
        else:
            result = score_run(rec.t, rec.signals, rec.metadata, settings, edition)
        rec.result = result
        if rec.grouped:
            groups.setdefault((rec.product, rec.group), []).append(rec)
        else:
            singles.append(_placed(result, rec))
            members.append([rec])
    sets = []
    mode_shift = unit_mode_shift(unit, [{'product': t.product, 'operating_point':
                                         t.operating_point} for t in singles]) if groups \
        else True
    for (product, group), recs in groups.items():
        recs.sort(key=_period)
        check_one_device(recs, f'{product} sine set' + (f' {group}' if group else ''))
        _check_periods(recs, product)
        if lone_periods_as_runs and len(recs) == 1:
            result = _placed(recs[0].result, recs[0])
        else:
            result = score_sine_group([(r.t, r.signals, r.metadata) for r in recs], settings,
                                      edition, singles=[r.result for r in recs],
                                      mode_shift=mode_shift)
            result.notes = [n for r in recs for n in r.notes] + result.notes
            result.id = group or '+'.join(r.id for r in recs if r.id)
        sets.append(result)
        members.append(recs)
    return singles, sets, members


def device_of(meta):
    """What a run was recorded from, as far as its metadata tell: the governor (kind and
    name; in-process runs and field logs name none), the mode and the unit (its keys)."""
    gov = meta.get('governor') if isinstance(meta.get('governor'), dict) else {}
    return {'governor': gov.get('kind'), 'name': gov.get('name'),
            'mode': meta.get('mode') or 'in-process', 'unit': meta.get('unit')}


def governor_entry(recordings):
    """``{'governor': {kind, name, mode}}`` for a test's entry in a document when its runs
    name their governor (graph runs: run/metadata ``governor``), else ``{}`` (in-process
    runs and field logs): the device under test, as its bags recorded it."""
    seen = []
    for rec in recordings:
        d = device_of(rec.metadata)
        item = {'kind': d['governor'], 'name': d['name'], 'mode': d['mode']}
        if d['governor'] and item not in seen:
            seen.append(item)
    return {'governor': seen[0] if len(seen) == 1 else seen} if seen else {}


def _device_text(rec):
    d = device_of(rec.metadata)
    who = f'{d["governor"]} governor {d["name"]}' if d['governor'] else 'no governor named'
    return f'{rec.path or rec.id or rec.metadata.get("test")} ({who}, mode {d["mode"]})'


def check_one_device(recordings, where):
    """
    Refuse (InputError) recordings that are to be scored as one (a sine set's periods, a
    campaign's tests) when they come from different governors, modes or units: one
    ``F(jw)`` or one capacity of two devices is neither's. Names the first two that differ
    and what differs.
    """
    from ..errors import InputError
    if len(recordings) < 2:
        return
    first = recordings[0]
    ref = device_of(first.metadata)
    for rec in recordings[1:]:
        this = device_of(rec.metadata)
        differ = [k for k in ('governor', 'name', 'mode')
                  if this[k] != ref[k]]
        if ref['unit'] is not None and this['unit'] is not None and this['unit'] != ref['unit']:
            differ.append('unit')
        if differ:
            raise InputError(
                f'{where}: {_device_text(first)} and {_device_text(rec)} differ in '
                f'{", ".join(differ)}: runs of different governors, modes or units are not '
                'scored as one; score them apart')


def _check_periods(recordings, product):
    """Refuse a sine set that holds one period twice (which would weigh it twice)."""
    from ..errors import InputError
    seen = {}
    for rec in recordings:
        period = _period(rec)
        if period in seen:
            raise InputError(
                f'{product} sine set: the {period:g} s period twice ({seen[period]} and '
                f'{rec.path or rec.id}); keep one of them')
        seen[period] = rec.path or rec.id


def _placed(result, rec):
    """``result`` as its recording's test in a document: its id, extra keys and notes."""
    result.notes = list(rec.notes) + result.notes
    result.id, result.extra = rec.id, dict(rec.extra)
    return result


def build_document(singles, sets, edition, settings=None, *, unit=None, head=None,
                   series=None, provenance=None, tail=None, diagnosis=True):
    """
    The results document of scored tests.

    Parameters
    ----------
    singles, sets : list of TestResult
        As :func:`score_recordings` returns them (``id`` and ``extra`` set).
    edition : str
    settings : EvaluationSettings, optional
    unit : UnitConfig, optional
        The unit the document is about (shown; decides FCR-D's sine periods).
    head : dict, optional
        The leading keys of the document (``programme``, ``kind``, ``manifest``...).
    series : dict, optional
        Test id -> ``{'t', 'gv', 'info'}`` for the diagnosis's activation hints.
    provenance : dict, optional
        Where the document's inputs came from (:mod:`kaplan_fcr_ros.provenance`).
    tail : dict, optional
        Keys after the tests (``timing_s``...).
    diagnosis : bool
        Add the ``diagnosis`` (why a product fails and what would help); a sweep of many
        sets leaves it out (its rows and summaries are the same either way).

    Returns
    -------
    dict (the JSON form of ``results.json``).
    """
    settings = settings or EvaluationSettings()
    edition = str(edition or DEFAULT_EDITION)
    document = dict(head or {})
    document.setdefault('edition', edition)
    if 'unit' not in document:
        document['unit'] = unit.to_dict() if unit is not None else None
        document['unit_source'] = str(unit.source) if unit is not None else None
    document['settings'] = settings.to_dict()
    document['tests'] = [t.entry() for t in singles] + [g.entry() for g in sets]
    summary = summarise(singles, sets, edition, unit)
    document['summary'] = summary
    document['completeness'] = document_completeness(summary)
    if provenance is not None:
        document['provenance'] = provenance
    document.update(tail or {})
    if diagnosis:
        document['diagnosis'] = diagnose(document, series or {})
    return document


__all__ = ['build_document', 'document_exit_code', 'score_recordings']
