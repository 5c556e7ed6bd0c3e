"""
RunSpec: one typed, serialisable description of a run.

It holds what ``run/metadata`` records (:meth:`RunRequest.metadata
<kaplan_fcr_ros.sim.runner.RunRequest.metadata>`): the resolved unit (``UnitConfig.to_dict()``
with where it came from and the absolute path of its characteristic), the test, the operating
point, the edition, the endurance variant, the mode and options (``stop_s``: cut the signal
there). A spec is built from a request, from a bag's metadata or from its own JSON, and turns
back into the request it describes: the launcher hands it to every node whole, and
``kaplan-fcr run --spec FILE|BAG`` re-runs a recorded run exactly.

The operating point is carried as recorded, never rebuilt from a droop: the tested-droop rule
(:func:`tested_droop`) lives here once.
"""

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import InputError
from ..kinds import build_signal, kind_of
from ..signals.editions import DEFAULT_EDITION

SCHEMA = 1
#: Options a spec may carry (key: what it means).
OPTIONS = {'stop_s': 'cut the signal after this many seconds (sim time)',
           'replay_bag': 'replay: take the frequency as recorded in this bag',
           'settle_s': 'hold the first frequency this many seconds before the test signal'}
_CHARACTERISTIC = 'unit.characteristic'


def droop_key(product):
    """The operating-point key holding the droop of ``product``: ``fcr_n_droop`` for FCR-N
    (and replay, which runs FCR-N), else ``fcr_d_droop``. The tested-droop rule, once."""
    return 'fcr_n_droop' if product == 'fcr-n' else 'fcr_d_droop'


def tested_droop(test, op):
    """The tested product's droop (pu): FCR-N's for FCR-N tests and replay, else FCR-D's."""
    return float(getattr(op, droop_key(test.product)))


def product_droop(product, operating_point):
    """
    :func:`tested_droop` of a plain operating-point dict (as recorded in results and bags).

    Parameters
    ----------
    product : str
        ``fcr-n``, ``fcr-d-up`` or ``fcr-d-down``.
    operating_point : dict
        ``fcr_n_droop`` / ``fcr_d_droop`` (pu), either absent or None when not known.

    Returns
    -------
    float or None
        The droop (pu), None when the dict does not hold it.
    """
    value = (operating_point or {}).get(droop_key(product))
    return None if value is None else float(value)


def tested_capacity_mw(model, test, op):
    """``|dP_theo|`` of the tested product (MW) at ``op`` (for replay, of FCR-N)."""
    return model.capacity_mw(test.product, op.load_gv, tested_droop(test, op),
                             op.fcr_n_droop if test.product != 'fcr-n' else 0.0)


@dataclass
class RunSpec:
    """Everything that determines a run (JSON-serialisable, deterministic)."""

    unit: dict
    test: str
    operating_point: dict
    edition: str = DEFAULT_EDITION
    endurance: bool = False
    unit_source: str = 'defaults'
    characteristic: str = ''
    mode: str = 'in-process'
    options: dict = field(default_factory=dict)

    def __post_init__(self):
        if not isinstance(self.unit, dict):
            raise InputError(f'run spec: unit is {type(self.unit).__name__}, expected the '
                             'resolved unit as an object (UnitConfig.to_dict())')
        if not isinstance(self.operating_point, dict) or \
                'load_gv' not in self.operating_point:
            raise InputError(f'run spec: operating_point {self.operating_point!r}, expected an '
                             'object with load_gv, fcr_n_droop, fcr_d_droop, lfsm, mode_shift')
        self.test, self.edition = str(self.test), str(self.edition)
        self.endurance = bool(self.endurance)
        self.options = dict(self.options or {})
        unknown = sorted(set(self.options) - set(OPTIONS))
        if unknown:
            raise InputError(f'run spec: unknown option(s) {", ".join(unknown)} (expected '
                             f'some of {", ".join(OPTIONS)})')
        stop = self.options.get('stop_s')
        if stop is not None and not (isinstance(stop, (int, float)) and not
                                     isinstance(stop, bool) and math.isfinite(stop) and stop > 0):
            raise InputError(f'run spec: options.stop_s {stop!r}, expected seconds > 0')
        if stop is None:
            self.options.pop('stop_s', None)
        check_settle(self.options.get('settle_s'), 'run spec: options.settle_s')

    # -- building ----------------------------------------------------------------------
    @classmethod
    def from_request(cls, request, mode=None):
        """The spec of a :class:`~kaplan_fcr_ros.sim.runner.RunRequest` (its unit in memory
        included)."""
        unit = request.unit
        return cls(unit=unit.to_dict(), test=request.test.name,
                   operating_point=request.op.to_dict(), edition=str(request.edition),
                   endurance=bool(request.endurance), unit_source=str(unit.source),
                   characteristic=str(unit.characteristic_path),
                   mode=mode or 'in-process',
                   options=dict(getattr(request, 'options', None) or {}))

    @classmethod
    def from_metadata(cls, meta, where='run/metadata'):
        """The spec a ``run/metadata`` record describes (bags recorded before RunSpec too)."""
        if not isinstance(meta, dict):
            raise InputError(f'{where}: {type(meta).__name__}, expected a JSON object')
        missing = [k for k in ('unit', 'test', 'operating_point') if meta.get(k) is None]
        if missing:
            raise InputError(f'{where}: no {", ".join(missing)}; expected the metadata of a '
                             'simulated run (a bag imported from CSV or a field log cannot be '
                             're-run)')
        return cls(unit=meta['unit'], test=meta['test'],
                   operating_point=meta['operating_point'],
                   edition=str(meta.get('edition') or DEFAULT_EDITION),
                   endurance=bool(meta.get('endurance', False)),
                   unit_source=str(meta.get('unit_source') or 'defaults'),
                   characteristic=str(meta.get('characteristic') or ''),
                   mode=str(meta.get('mode') or 'in-process'),
                   options=dict(meta.get('options') or {}))

    @classmethod
    def from_bag(cls, path):
        """The spec of a recorded bag (its ``run/metadata``). A replay bag replays the
        frequency it recorded (exact even when the original source is gone)."""
        from ..bag.reader import read_bag
        bag = read_bag(path)
        if bag.metadata is None:
            raise InputError(f'bag {path}: no run/metadata; expected a bag of a simulated run')
        spec = cls.from_metadata(bag.metadata, f'bag {path}: run/metadata')
        if spec.test.startswith('replay:') and 'replay_bag' not in spec.options:
            spec.options['replay_bag'] = str(Path(path).resolve())
        return spec

    def to_json(self, indent=None):
        return json.dumps(self.to_dict(), indent=indent, sort_keys=True)

    def to_dict(self):
        return {'schema': SCHEMA, 'unit': self.unit, 'unit_source': self.unit_source,
                'characteristic': self.characteristic, 'test': self.test,
                'operating_point': dict(self.operating_point), 'edition': self.edition,
                'endurance': self.endurance, 'mode': self.mode, 'options': dict(self.options)}

    @classmethod
    def from_json(cls, text, where='run spec'):
        try:
            data = json.loads(text)
        except ValueError as exc:
            raise InputError(f'{where}: not valid JSON ({exc})') from None
        if not isinstance(data, dict):
            raise InputError(f'{where}: {type(data).__name__}, expected a JSON object')
        if 'schema' not in data:
            # A run/metadata record (e.g. copied out of a bag) is a spec too.
            return cls.from_metadata(data, where)
        if data['schema'] != SCHEMA:
            raise InputError(f'{where}: schema {data["schema"]!r}, expected {SCHEMA}')
        data = dict(data)
        data.pop('schema', None)
        unknown = sorted(set(data) - set(cls.__dataclass_fields__))
        if unknown:
            raise InputError(f'{where}: unknown key(s) {", ".join(unknown)}')
        return cls(**data)

    @classmethod
    def load(cls, path):
        """A spec from a file: a spec JSON, a ``run/metadata`` JSON, or a bag (directory or
        ``.mcap``)."""
        path = Path(path)
        if not path.exists():
            raise InputError(f'--spec {path}: no such file or bag')
        if path.is_dir() or path.suffix == '.mcap':
            return cls.from_bag(path)
        from ..input_files import CONFIG_BYTES, read_text
        text = read_text(path, f'--spec {path}', CONFIG_BYTES,
                         'a spec JSON, a run/metadata JSON or a bag')
        return cls.from_json(text, f'--spec {path}')

    def with_(self, **changes):
        """A copy with fields changed (``options`` merged; a ``None`` option removed)."""
        data = self.to_dict()
        data.pop('schema')
        options = dict(data['options'])
        for key, value in (changes.pop('options', None) or {}).items():
            if value is None:
                options.pop(key, None)
            else:
                options[key] = value
        data.update(changes, options=options)
        return RunSpec(**data)

    # -- the run it describes ----------------------------------------------------------
    @property
    def test_spec(self):
        from ..signals.catalog import parse_test
        return parse_test(self.test)

    @property
    def op(self):
        from ..model.unit import OperatingPoint
        keys = ('load_gv', 'fcr_n_droop', 'fcr_d_droop', 'lfsm', 'mode_shift')
        unknown = sorted(set(self.operating_point) - set(keys))
        if unknown:
            raise InputError(f'run spec: operating_point has unknown key(s) '
                             f'{", ".join(unknown)} (expected {", ".join(keys)})')
        try:
            return OperatingPoint(**self.operating_point)
        except (TypeError, ValueError) as exc:
            raise InputError(f'run spec: operating_point {self.operating_point!r}: {exc}') \
                from None

    @property
    def droop(self):
        """The tested product's droop (pu)."""
        return tested_droop(self.test_spec, self.op)

    def unit_config(self):
        """The :class:`~kaplan_fcr_ros.unit_config.UnitConfig` the spec holds."""
        from ..unit_config import DEFAULT_UNIT, UnitConfig
        data = json.loads(json.dumps(self.unit))  # a deep copy of plain JSON
        origin = None
        given = (data.get('unit') or {}).get('characteristic')
        if self.characteristic and given is not None:
            target = Path(self.characteristic)
            relative = Path(str(given)).expanduser()
            if relative.is_absolute():
                origin = DEFAULT_UNIT.parent
            else:
                # Keep the unit dict as recorded when a folder resolves it to the recorded
                # characteristic (the unit file's, the shipped one's); else pin the path.
                source = Path(self.unit_source)
                for folder in ([source.parent] if source.suffix else []) + [
                        DEFAULT_UNIT.parent, Path.cwd()]:
                    if (folder / relative).resolve() == target.resolve():
                        origin = folder.resolve()
                        break
            if origin is None:
                data['unit']['characteristic'] = str(target)
                origin = DEFAULT_UNIT.parent
        try:
            return UnitConfig(data, origin or DEFAULT_UNIT.parent, self.unit_source,
                              origins={_CHARACTERISTIC: origin} if origin else None)
        except InputError as exc:
            raise InputError(f'run spec: unit: {exc}') from None

    def signal(self):
        """The frequency signal of the run (cut at ``options.stop_s``)."""
        test, op = self.test_spec, self.op
        bag = self.options.get('replay_bag')
        if kind_of(test).from_file and bag:
            signal = _recorded_frequency(bag, test)
        else:
            signal = build_signal(test, self.edition, self.endurance,
                                  combination=op.fcr_n_droop > 0)
        signal = cut_signal(signal, self.options.get('stop_s'))
        if bag:
            return signal  # a replay of a bag: its settle phase, if any, was recorded
        return settled(signal, self.options.get('settle_s'))

    def to_request(self, signal=True):
        """The :class:`~kaplan_fcr_ros.sim.runner.RunRequest` the spec describes
        (``signal=False``: without its signal, for the governor and plant, which are given
        the frequency tick by tick)."""
        from ..signals.editions import load_edition
        load_edition(self.edition)
        return RunRequest(self.unit_config(), self.test_spec, self.op,
                          self.signal() if signal else None, self.edition, self.endurance,
                          options=dict(self.options))


@dataclass
class RunRequest:
    """Everything one lane needs: unit, test, operating point, signal and edition."""

    unit: object  # UnitConfig
    test: object  # TestSpec
    op: object  # OperatingPoint
    signal: object  # Signal
    edition: str = DEFAULT_EDITION
    endurance: bool = False
    #: Run options (sim/spec.py OPTIONS, e.g. ``stop_s``); recorded in the metadata when set.
    options: dict = field(default_factory=dict)

    def capacity_mw(self, model=None):
        """``|dP_theo|`` of the tested product (MW); for replay, of FCR-N."""
        from ..model.unit import UnitModel
        return tested_capacity_mw(model or UnitModel(self.unit), self.test, self.op)

    def metadata(self, model=None, mode='in-process'):
        """The run's ``run/metadata`` record (JSON-serialisable; deterministic)."""
        from .. import DT, __version__
        from ..model.unit import UnitModel
        model = model or UnitModel(self.unit)
        fcr_n_capacity = (model.capacity_mw('fcr-n', self.op.load_gv, self.op.fcr_n_droop)
                          if self.op.fcr_n_droop > 0 else None)
        meta = {
            'software': {'name': 'kaplan_fcr_ros', 'version': __version__},
            'test': self.test.name,
            'kind': self.test.kind,
            'product': self.test.product,
            'direction': self.test.direction,
            'period_s': self.test.period_s or None,
            'edition': str(self.edition),
            'endurance': self.endurance,
            'operating_point': self.op.to_dict(),
            'capacity_mw': self.capacity_mw(model),
            'fcr_n_capacity_mw': fcr_n_capacity,
            'baseline_mw': float(model.cam_power_mw(self.op.load_gv)[0]),
            'unit': self.unit.to_dict(),
            'unit_source': self.unit.source,
            'characteristic': str(self.unit.characteristic_path),
            'mode': mode,
            'dt_s': DT,
            'events': _jsonable(self.signal.events),
        }
        if self.signal is not None and len(self.signal.f):
            from .lanes import start_setpoint
            meta['start'] = {'expected_pu': start_setpoint(self, model),
                             'frequency_hz': float(self.signal.f[0])}
        if self.options.get('settle_s'):
            from ..evaluation.settle import settle_spec
            meta['settle'] = settle_spec(float(self.options['settle_s']), meta)
        if self.options:
            meta['options'] = _jsonable(dict(self.options))
        return meta


def _jsonable(value):
    import numpy as np
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    return value


def cut_signal(signal, stop_s):
    """``signal`` cut after ``stop_s`` seconds (the whole signal for ``None`` or a longer
    time); at least two ticks."""
    from .. import DT
    if stop_s is None:
        return signal
    if isinstance(stop_s, bool) or not (isinstance(stop_s, (int, float)) and
                                        math.isfinite(stop_s) and stop_s > 0):
        raise InputError(f'stop_s {stop_s!r}: expected seconds of sim time, > 0')
    n = max(2, int(round(float(stop_s) / DT)))
    if n >= len(signal.f):
        return signal
    return type(signal)(signal.t[:n].copy(), signal.f[:n].copy(), dict(signal.events))


def check_settle(settle_s, where='--settle'):
    """A settle time (s): None, or a number 0 to ``MAX_SETTLE_S``; InputError otherwise."""
    from ..signals.signal import MAX_SETTLE_S
    if settle_s is None:
        return None
    if isinstance(settle_s, bool) or not (isinstance(settle_s, (int, float)) and
                                          math.isfinite(settle_s) and
                                          0 <= settle_s <= MAX_SETTLE_S):
        raise InputError(f'{where} {settle_s!r}: expected seconds of sim time, 0 to '
                         f'{MAX_SETTLE_S:g}')
    return float(settle_s)


def settled(signal, settle_s):
    """``signal`` with its settle phase (signals/signal.with_settle) when ``settle_s``."""
    if not settle_s:
        return signal
    from ..signals.signal import with_settle
    return with_settle(signal, check_settle(settle_s))


def with_settle_option(request, settle_s):
    """``request`` with a settle phase of ``settle_s`` seconds before its test signal (the
    run option ``settle_s``, which every node that rebuilds the signal from the spec
    applies the same way). 0 or None: ``request`` as it is."""
    import dataclasses
    if not check_settle(settle_s) or request.options.get('settle_s'):
        return request
    return dataclasses.replace(request, signal=settled(request.signal, settle_s),
                               options=dict(request.options, settle_s=float(settle_s)))


def _recorded_frequency(path, test):
    """The frequency a replay bag recorded, tick by tick (its events as the metadata says)."""
    import numpy as np

    from .. import DT
    from ..bag.reader import read_bag
    from ..signals.signal import Signal
    from ..topics import FREQUENCY
    bag = read_bag(path)
    _t, f = bag.series(bag.find_topic(FREQUENCY.name))
    f = np.asarray(f, dtype=float)
    if len(f) < 2:
        raise InputError(f'replay bag {path}: {len(f)} frequency samples, expected at least 2')
    events = dict((bag.metadata or {}).get('events') or {'kind': 'replay',
                                                         'source': test.source})
    return Signal(np.arange(len(f)) * DT, f, events)


def load_spec(text):
    """A spec from a node parameter: JSON text (``{...}``) or the path of a spec file."""
    text = str(text).strip()
    if text.startswith('{'):
        return RunSpec.from_json(text, 'run_spec')
    return RunSpec.load(text)


__all__ = ['RunRequest', 'RunSpec', 'cut_signal', 'droop_key', 'load_spec', 'product_droop',
           'tested_droop']
