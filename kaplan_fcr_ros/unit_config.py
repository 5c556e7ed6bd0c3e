"""
Unit configuration: the schema of a unit YAML file, its validation and dotted-key overrides.

Every field carries its type, unit, symbol (as used in docs/model.md), range and the study's
value as default. Loading validates type, range and unknown keys, and names the offending field.
"""

import copy
import functools
import math
from dataclasses import dataclass
from pathlib import Path

import yaml

from . import safe_yaml
from .errors import InputError
from .resources import data_root

#: The folder holding the shipped ``config/`` (package data when installed, the clone's top
#: level in a source checkout: :mod:`kaplan_fcr_ros.resources`).
PACKAGE_ROOT = data_root()
DEFAULT_UNIT = PACKAGE_ROOT / 'config' / 'units' / 'study_unit.yaml'


_BOOLS = {'true': True, 'false': False, 'yes': True, 'no': False, 'on': True, 'off': False}


@dataclass(frozen=True)
class Field:
    """Metadata of one configuration field."""

    kind: type  # float, bool, str
    default: object
    unit: str
    symbol: str
    description: str
    minimum: float = -math.inf
    maximum: float = math.inf
    choices: tuple = ()
    #: A file path: relative values resolve against the file that set them.
    is_path: bool = False

    def coerce(self, key, value):
        """Return ``value`` checked against this field, raising ValueError naming ``key``."""
        if self.kind is bool:
            if isinstance(value, bool):
                return value
            if isinstance(value, str) and value.strip().lower() in _BOOLS:
                return _BOOLS[value.strip().lower()]
            raise InputError(f'{key}: expected true or false, got {_short(value)}')
        if self.kind is str:
            if not isinstance(value, str):
                raise InputError(f'{key}: expected a string, got {_short(value)}')
            if self.choices and value not in self.choices:
                raise InputError(f'{key}: expected one of {", ".join(self.choices)}, '
                                 f'got {_short(value)}')
            if len(value) > 4096 or '\x00' in value:
                raise InputError(f'{key}: expected a plain string of at most 4096 characters, '
                                 f'got {_short(value)}')
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float, str)):
            raise InputError(f'{key}: expected a number in {self.unit or "pu"}, '
                             f'got {_short(value)}')
        try:
            number = float(value)
        except (ValueError, OverflowError):
            raise InputError(
                f'{key}: expected a number in {self.unit or "pu"}, got {_short(value)}') from None
        if not math.isfinite(number) or not self.minimum <= number <= self.maximum:
            raise InputError(
                f'{key}: {number:g} {self.unit} is outside the allowed range '
                f'[{self.minimum:g}, {self.maximum:g}] {self.unit}')
        return number


def _servo(time_constant, delay, backlash, dead_band, rate):
    return {
        'time_constant_s': Field(float, time_constant, 's', 'T_s', 'first-order servo time',
                                 0.001, 10.0),
        'delay_s': Field(float, delay, 's', 'T_del', 'input delay', 0.0, 5.0),
        'backlash_pu': Field(float, backlash, 'pu', 'BL', 'total mechanical backlash width',
                             0.0, 0.1),
        'dead_band_pu': Field(float, dead_band, 'pu', 'DB', 'total dead-band width', 0.0, 0.1),
        'rate_open_pu_s': Field(float, rate, 'pu/s', 'RL_open', 'opening rate limit', 1e-4, 10.0),
        'rate_close_pu_s': Field(float, rate, 'pu/s', 'RL_close', 'closing rate limit', 1e-4,
                                 10.0),
    }


def _pi(gain, feedback_time):
    return {
        'gain': Field(float, gain, '', 'K', 'PI gain factor (Kp = K/Ep)', 0.0, 100.0),
        'feedback_time_s': Field(float, feedback_time, 's', 'T_feedback',
                                 'droop feedback time (Ki = 1/(Ep T_feedback))', 1e-3, 1000.0),
    }


#: The schema; defaults are the study's unit (docs/model.md).
SCHEMA = {
    'unit': {
        'name': Field(str, 'study_unit', '', '', 'unit name, used in file names'),
        'rated_power_mw': Field(float, 48.0, 'MW', 'P_nom', 'rated power', 0.1, 5000.0),
        'nominal_head_m': Field(float, 33.0, 'm', 'h_nom', 'head of the characteristic', 0.1,
                                2000.0),
        'head_m': Field(float, 33.4, 'm', 'h_act', 'gross head during the test', 0.1, 2000.0),
        'characteristic': Field(str, '../characteristics/synthetic_kaplan.npz', '', '',
                                'turbine characteristic file (NPZ or CSV), relative to the '
                                'unit file that sets it', is_path=True),
    },
    'waterway': {
        'water_time_constant_s': Field(float, 1.2, 's', 'T_W', 'water starting time', 0.001,
                                       10.0),
        'compensation_time_constant_s': Field(float, 0.0, 's', 'T_comp',
                                              'low-pass on G before the waterway (0 = off)',
                                              0.0, 10.0),
    },
    'guide_vane_servo': _servo(0.8, 0.2, 0.0035, 0.0035, 0.05),
    'runner_servo': _servo(0.8, 1.0, 0.0035, 0.0065, 0.03),
    'governor': {
        'feedback': Field(str, 'guide_vane', '', '', 'droop feedback variant',
                          choices=('guide_vane', 'active_power', 'tabulated_guide_vane')),
        'power_feedback_time_s': Field(float, 30.0, 's', 'T_P',
                                       'integral time of the active-power loop', 0.1, 1000.0),
        'stability': _pi(0.25, 31.0),
        'performance': _pi(0.25, 1.9),
        'mode_shift': {
            'enabled': Field(bool, True, '', '', 'FCR-D performance-mode shifting'),
            'threshold_hz': Field(float, 0.2, 'Hz', '', 'deviation that switches it on', 0.0,
                                  1.0),
            'max_on_s': Field(float, 10.0, 's', '', 'longest time on', 0.0, 60.0),
            'block_s': Field(float, 300.0, 's', '', 'blocked time after switching off', 0.0,
                             3600.0),
        },
        'lfsm_droop': Field(float, 0.0, 'pu', 'Ep_LFSM', 'LFSM droop (0 = take the FCR-D droop)',
                            0.0, 1.0),
    },
    'capacity': {
        'fcr_n_method': Field(str, 'mean', '', '',
                              "FCR-N dP_theo from the up and down responses: 'mean' or 'min' "
                              '(the TSOs allow either)', choices=('mean', 'min')),
    },
}


def _defaults(schema):
    return {k: _defaults(v) if isinstance(v, dict) else v.default for k, v in schema.items()}


def _short(value, limit=60):
    text = repr(value)
    return text if len(text) <= limit else text[:limit - 3] + '...'


def _validate(schema, data, prefix=''):
    if not isinstance(data, dict):
        raise InputError(f'{prefix.rstrip(".") or "unit file"}: expected a mapping, got '
                         f'{_short(data)}')
    out = {}
    for key, value in data.items():
        dotted = prefix + str(key)
        if key not in schema:
            raise InputError(f'{dotted}: unknown key (expected one of {", ".join(schema)})')
        spec = schema[key]
        out[key] = _validate(spec, value, dotted + '.') if isinstance(spec, dict) \
            else spec.coerce(dotted, value)
    return out


def _merge(base, over):
    for key, value in over.items():
        if isinstance(value, dict):
            _merge(base[key], value)
        else:
            base[key] = value
    return base


def field(key):
    """Return the :class:`Field` of a dotted key, or raise ValueError naming it."""
    node = SCHEMA
    for part in key.split('.'):
        if not isinstance(node, dict) or part not in node:
            raise InputError(f'{key}: unknown unit key')
        node = node[part]
    if isinstance(node, dict):
        raise InputError(f'{key}: is a section, expected a field (one of {", ".join(node)})')
    return node


@functools.lru_cache(maxsize=4096)
def _resolved(value, origin):
    # Once per value and origin in a process: a run's metadata asks per lane, and the file
    # system walk of Path.resolve was a third of simulate() for 10 000 short lanes.
    path = Path(value).expanduser()
    return path if path.is_absolute() else (origin / path).resolve()


def _copy_tree(node):
    """A deep copy of YAML-like data (mappings, lists, scalars), faster than copy.deepcopy."""
    if isinstance(node, dict):
        return {k: _copy_tree(v) for k, v in node.items()}
    if isinstance(node, list):
        return [_copy_tree(v) for v in node]
    if node is None or isinstance(node, (str, int, float, bool)):
        return node
    return copy.deepcopy(node)


class UnitConfig:
    """
    A validated unit configuration (nested dict) and where it was loaded from.

    Path fields (``unit.characteristic``) remember the folder of the file that set them: a
    value the unit file gives resolves against that file, an inherited default against the
    shipped unit's folder, a ``--set`` value against the current directory.
    """

    def __init__(self, data=None, base_dir=None, source='defaults', origins=None):
        given = _validate(SCHEMA, data or {})
        merged = _merge(_defaults(SCHEMA), given)
        self.data = merged
        self.base_dir = Path(base_dir) if base_dir else DEFAULT_UNIT.parent
        self.source = str(source)
        self.origins = {key: DEFAULT_UNIT.parent for key in _path_keys()}
        for key in _path_keys():
            if _given(given, key):
                self.origins[key] = self.base_dir
        self.origins.update(origins or {})

    @classmethod
    def load(cls, path=None):
        """Load and validate a unit YAML file (default: the shipped study unit)."""
        path = Path(path) if path else DEFAULT_UNIT
        data = safe_yaml.load(path, 'unit file')
        if data is None:
            data = {}
        try:
            return cls(data, path.resolve().parent, path)
        except InputError as exc:
            raise InputError(f'unit file {path}: {exc}') from None

    def get(self, key):
        """Return the value of a dotted key."""
        field(key)
        node = self.data
        for part in key.split('.'):
            node = node[part]
        return node

    def with_overrides(self, overrides):
        """
        Return a copy with dotted-key overrides applied (values may be strings, as on the
        command line; a relative path resolves against the current directory).
        """
        data = copy.deepcopy(self.data)
        origins = dict(self.origins)
        for key, value in dict(overrides).items():
            spec = field(key)
            node = data
            parts = key.split('.')
            for part in parts[:-1]:
                node = node[part]
            node[parts[-1]] = spec.coerce(key, value)
            if spec.is_path:
                origins[key] = Path.cwd()
        out = UnitConfig.__new__(UnitConfig)
        out.data = _merge(_defaults(SCHEMA), _validate(SCHEMA, data))
        out.base_dir, out.source, out.origins = self.base_dir, self.source, origins
        return out

    def resolve_path(self, key):
        """Absolute path of the path field ``key``, against the file that set it."""
        value, origin = str(self.get(key)), Path(self.origins[key])
        if origin.is_absolute():
            return _resolved(value, origin)
        return _resolved.__wrapped__(value, origin)  # against the current directory: no cache

    @property
    def characteristic_path(self):
        """Absolute path of the characteristic file."""
        return self.resolve_path('unit.characteristic')

    def to_dict(self):
        """Return a deep copy of the resolved configuration."""
        return _copy_tree(self.data)

    def to_yaml(self):
        """
        Return the resolved configuration as YAML text: a complete unit file that works from
        any folder (path fields written as absolute paths).
        """
        data = self.to_dict()
        for key in _path_keys():
            node = data
            parts = key.split('.')
            for part in parts[:-1]:
                node = node[part]
            node[parts[-1]] = str(self.resolve_path(key))
        return yaml.safe_dump(data, sort_keys=False)


def _path_keys(schema=SCHEMA, prefix=''):
    out = []
    for key, spec in schema.items():
        if isinstance(spec, dict):
            out += _path_keys(spec, f'{prefix}{key}.')
        elif spec.is_path:
            out.append(prefix + key)
    return out


def _given(data, key):
    node = data
    for part in key.split('.'):
        if not isinstance(node, dict) or part not in node:
            return False
        node = node[part]
    return True


def parse_set(items):
    """Parse ``KEY=VALUE`` strings from the command line into a dict."""
    out = {}
    for item in items or ():
        key, sep, value = item.partition('=')
        if not sep or not key:
            raise InputError(f'--set {item!r}: expected KEY=VALUE with a dotted unit key')
        field(key.strip())
        out[key.strip()] = value.strip()
    return out
