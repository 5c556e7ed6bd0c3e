"""
What scoring needs per test kind, looked up by the kind's name (``step``, ``ramp``, ``sine``,
``replay``; :data:`kaplan_fcr_ros.signals.catalog.KINDS`): the scorer that fills a
:class:`~kaplan_fcr_ros.evaluation.results.TestResult` from one run, and the detector of the
sequence's event times in recorded frequency (field data carry none), as the ``events`` of
``run/metadata``. The kinds' other parts (signal, operating point, flags) are in
:mod:`kaplan_fcr_ros.kinds`, a layer below; their figures in the report's layer.
"""

from ..signals.catalog import KINDS
from ..signals.sequences import sine_periods
from .events import detect_ramp_events, detect_step_windows
from .normal import score_replay_run
from .ramp import score_ramp_run
from .series import NotEvaluable
from .sine import score_sine_run
from .steady import score_step_run


def _step_events(t, f, spec, edition):
    return {'windows': {k: list(v) for k, v in detect_step_windows(t, f, edition).items()}}


def _ramp_events(t, f, spec, edition):
    return {'ramps': detect_ramp_events(t, f, spec.direction, edition)}


def _sine_events(t, f, spec, edition):
    # The stationary part is the last periods of the file (the fit needs no event times).
    table = {row['period_s']: row for row in sine_periods(edition)}
    return {'stationary_periods': table.get(spec.period_s, {}).get('stationary', 5)}


def _no_events(t, f, spec, edition):
    return {}


#: ``score(result, t, f, p, signals, meta, settings, data, partial)`` per kind.
SCORERS = {'step': score_step_run, 'ramp': score_ramp_run, 'sine': score_sine_run,
           'replay': score_replay_run}
#: ``detect(t, f, spec, edition) -> events`` per kind.
EVENT_DETECTORS = {'step': _step_events, 'ramp': _ramp_events, 'sine': _sine_events,
                   'replay': _no_events}
assert tuple(SCORERS) == tuple(EVENT_DETECTORS) == KINDS, 'one entry per kind of KINDS'


def scorer(kind):
    """The scorer of a kind name; NotEvaluable for any other value (a doctored bag's)."""
    found = SCORERS.get(kind) if isinstance(kind, str) else None
    if found is None:
        raise NotEvaluable(f'test kind {kind!r}: expected {", ".join(KINDS[:-1])} or '
                           f'{KINDS[-1]}')
    return found


def detect_events(spec, t, f, edition):
    """The events of test ``spec`` (a TestSpec) found in recorded frequency ``f``."""
    return EVENT_DETECTORS[spec.kind](t, f, spec, edition)


__all__ = ['EVENT_DETECTORS', 'SCORERS', 'detect_events', 'scorer']
