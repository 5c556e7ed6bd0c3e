"""
One record per test kind (``step``, ``ramp``, ``sine``, ``replay``): everything that differs
between kinds, in one place instead of ``if test.kind == ...`` in every layer.

A :class:`TestKind` holds

* ``build_signal(spec, edition, endurance, combination)``: the frequency sequence (a
  :class:`~kaplan_fcr_ros.signals.signal.Signal`);
* ``operating_point(spec, load, droop, fcr_n_droop, mode_shift)``: the controllers a test
  switches on (docs/requirements.md test rules);

and flags: ``grouped`` (runs of one product are scored together, the sine periods into one
``F(jw)``), ``periodic`` (the test name carries a period), ``combination`` (takes an FCR-N
droop beside the tested product), ``prequalification`` (may appear in a programme),
``from_file`` (the signal is a recording the test names: its name carries a path) and
``mode_signals`` (scored with the performance-mode signals: Requirement 13).

What a kind needs from a layer above is looked up by kind name in that layer, so that this
module imports none of them: the scorer and the event detector in
:mod:`kaplan_fcr_ros.evaluation.by_kind`, the report's figure in
:mod:`kaplan_fcr_ros.prequal.report` (``FIGURES``).

:func:`entry_kind` and :func:`names_a_set` read the test names of programme entries and
results documents, where a periodic test may be named without its period (``fcr-n-sine``:
one run per period listed, scored as one set).

Layering: this module sits above ``signals/`` and ``model/`` and below ``evaluation/``,
``sim/``, ``prequal/`` and the CLI (docs/architecture.md, "Layers").
"""

from dataclasses import dataclass
from typing import Callable

from .model.unit import OperatingPoint
from .signals.catalog import KINDS, PRODUCTS, parse_test
from .signals.replay import load_frequency
from .signals.sequences import fcr_d_ramp, fcr_n_step, sine
from .signals.editions import DEFAULT_EDITION


@dataclass(frozen=True)
class TestKind:
    """What one kind of test needs from every layer (see the module docstring)."""

    __test__ = False  # not a pytest class

    name: str
    build_signal: Callable
    operating_point: Callable
    grouped: bool = False
    periodic: bool = False
    combination: bool = False
    prequalification: bool = True
    from_file: bool = False
    mode_signals: bool = False


# --- signal builders -------------------------------------------------------------------------

def _step_signal(spec, edition, endurance=False, combination=False):
    return fcr_n_step(edition, endurance)


def _ramp_signal(spec, edition, endurance=False, combination=False):
    return fcr_d_ramp(spec.direction, edition, endurance, combination)


def _sine_signal(spec, edition, endurance=False, combination=False):
    return sine(spec.product, spec.period_s, edition)


def _replay_signal(spec, edition, endurance=False, combination=False):
    return load_frequency(spec.source)


# --- operating-point rules -------------------------------------------------------------------

def _fcr_n_alone(spec, load, droop, fcr_n_droop=None, mode_shift=True):
    """FCR-N step, FCR-N sine and replay: FCR-N alone at ``droop``."""
    return OperatingPoint(load, fcr_n_droop=droop, mode_shift=False)


def droops_of(spec, droop, fcr_n_droop=None):
    """
    The droops a test of ``spec`` runs with, ``{'fcr_n_droop', 'fcr_d_droop'}`` (pu, 0 =
    off): ``droop`` for its own product; beside an FCR-D test, FCR-N's only for the kinds that
    combine them (the ramps' combination steps), else off. The one droop-to-operating-point
    rule: the kinds' operating points below and a campaign's CSV tests (``droop`` None when
    not given) take it from here.
    """
    if spec.product == 'fcr-n':
        return {'fcr_n_droop': droop, 'fcr_d_droop': 0.0}
    combined = kind_of(spec).combination and fcr_n_droop
    return {'fcr_d_droop': droop, 'fcr_n_droop': fcr_n_droop if combined else 0.0}


def _sine_point(spec, load, droop, fcr_n_droop=None, mode_shift=True):
    """Sines run the tested product alone; FCR-D sines with mode shifting blocked."""
    if spec.product == 'fcr-n':
        return _fcr_n_alone(spec, load, droop)
    return OperatingPoint(load, **droops_of(spec, droop), mode_shift=False)


def _ramp_point(spec, load, droop, fcr_n_droop=None, mode_shift=True):
    """FCR-D ramps: LFSM on, the unit's mode shifting; FCR-N beside it for combination tests."""
    return OperatingPoint(load, **droops_of(spec, droop, fcr_n_droop), lfsm=True,
                          mode_shift=mode_shift)


KIND_RECORDS = {
    'step': TestKind('step', _step_signal, _fcr_n_alone),
    'ramp': TestKind('ramp', _ramp_signal, _ramp_point, combination=True, mode_signals=True),
    'sine': TestKind('sine', _sine_signal, _sine_point, grouped=True, periodic=True),
    'replay': TestKind('replay', _replay_signal, _fcr_n_alone, prequalification=False,
                       from_file=True),
}
assert tuple(KIND_RECORDS) == KINDS, 'one record per kind of signals.catalog.KINDS'


def kind_of(test):
    """The record of a test: a TestSpec (or anything with ``.kind``) or a kind name."""
    name = test if isinstance(test, str) else getattr(test, 'kind', None)
    try:
        return KIND_RECORDS[name]
    except (KeyError, TypeError):
        raise ValueError(f'test kind {name!r}: expected {", ".join(KINDS[:-1])} or '
                         f'{KINDS[-1]}') from None


def entry_kind(name):
    """
    The record of the test that a programme entry or a results document names: a full test
    name, or a periodic test named without its period (``fcr-n-sine``); None when ``name``
    names no test (the callers that check entries say what is wrong).
    """
    text = str(name)
    for kind in KIND_RECORDS.values():
        if kind.periodic and text in {f'{product}-{kind.name}' for product in PRODUCTS}:
            return kind
    try:
        return kind_of(parse_test(text))
    except ValueError:
        return None


def names_a_set(name):
    """Whether ``name`` is a periodic test named without its period (``fcr-n-sine``): in a
    programme, one run per period of its ``periods``, scored as one set."""
    kind = entry_kind(name)
    return kind is not None and kind.periodic and ':' not in str(name)


def names_a_single_test(name):
    """Whether ``name`` is a prequalification test scored run by run (a step or a ramp: what
    counts for its own product in a programme's summary)."""
    kind = entry_kind(name)
    return kind is not None and kind.prequalification and not kind.grouped


def build_signal(spec, edition=DEFAULT_EDITION, endurance=False, combination=False):
    """The signal of a :class:`~kaplan_fcr_ros.signals.catalog.TestSpec`."""
    return kind_of(spec).build_signal(spec, edition, endurance, combination)


def operating_point_for(test, load, droop, fcr_n_droop=None, unit=None):
    """The operating point a test runs at (docs/requirements.md test rules)."""
    if unit is None:
        from .unit_config import UnitConfig
        unit = UnitConfig.load()
    return kind_of(test).operating_point(test, load, droop, fcr_n_droop,
                                         unit.get('governor.mode_shift.enabled'))
