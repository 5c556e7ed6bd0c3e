"""
A study's specification (``kaplan-fcr sweep SPEC.yaml``): the unit, edition, ``t_fme``, the
tests (programme entries) and the parameter sets, as a grid or as a random sample.

A spec file is YAML::

    name: tuning                  # optional, default the file's stem
    unit: my_unit.yaml            # optional, relative to the spec; default the study unit
    set: {waterway.compensation_time_constant_s: 1.2387}   # optional fixed overrides
    edition: 2023                 # default 2025
    t_fme: 0                      # default 1 s
    tests:                        # programme entries (or `programme: FILE`)
      - {test: fcr-n-sine, initial_gv: 0.75, droop: 0.04, periods: [10, 40]}
    grid:                         # dotted unit keys: {from, to, points} or a list of values
      governor.stability.gain: {from: 0.1, to: 1.0, points: 19}
      governor.stability.feedback_time_s: [2, 10, 50]
    # or
    sample:
      n: 500
      seed: 1
      parameters:
        waterway.water_time_constant_s: {uniform: [0.01, 2.0]}
        guide_vane_servo.backlash_pu: {normal: [0.0035, 0.002], bounds: [0, 0.012]}
        guide_vane_servo.delay_s: {lognormal: [-1.6, 0.5]}

Sets are numbered from 0. A grid's sets are the Cartesian product of its axes in the order
given, the last axis varying fastest. A sample draws each parameter in turn from one
``numpy.random.default_rng(seed)`` (``n`` values each), so the same spec gives the same sets
on any machine and in any execution order. ``normal: [mean, sd]``; ``lognormal: [mu, sigma]``
of ``ln(x)`` (numpy's convention: the median is ``exp(mu)``); ``uniform: [low, high]``. With
``bounds: [low, high]`` a normal or lognormal is truncated to them (values outside are drawn
again); without, a draw outside the key's allowed range is an error naming it.
"""

import hashlib
import itertools
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import __version__, safe_yaml
from ..errors import InputError
from ..kinds import names_a_set
from ..evaluation.settings import EvaluationSettings
from ..prequal.programme import check_entries, load_programme
from ..signals.editions import DEFAULT_EDITION, available_editions
from ..unit_config import UnitConfig, field

SPEC_KEYS = ('name', 'description', 'unit', 'set', 'edition', 't_fme', 'tests', 'programme',
             'grid', 'sample', 'chunk_size', 'resolved')
DISTRIBUTIONS = ('uniform', 'normal', 'lognormal')
#: Most parameter sets of one sweep, and most points on one grid axis.
MAX_SETS = 1_000_000
MAX_POINTS = 10_000
#: Default chunk: about this many lanes (runs) per chunk, at most ``MAX_CHUNK_SETS`` sets.
CHUNK_LANES = 2048
MAX_CHUNK_SETS = 1000


def _short(value, limit=60):
    text = repr(value)
    return text if len(text) <= limit else text[:limit - 3] + '...'


def _is_number(value):
    return not isinstance(value, bool) and isinstance(value, (int, float)) and \
        math.isfinite(float(value))


def _integer(where, key, value, low, high):
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise InputError(f'{where}: {key} is {_short(value)}, expected an integer from {low} '
                         f'to {high}')
    return int(value)


def _numbers(where, key, value, count):
    if not isinstance(value, list) or len(value) != count or \
            not all(_is_number(v) for v in value):
        raise InputError(f'{where}: {key} is {_short(value)}, expected a list of {count} '
                         'finite numbers')
    return [float(v) for v in value]


def _field(where, key):
    if not isinstance(key, str):
        raise InputError(f'{where}: key {_short(key)} is not a dotted unit key')
    try:
        return field(key)
    except InputError as exc:
        raise InputError(f'{where}: {exc}') from None


def _coerce(where, key, spec, value, base_dir):
    """One value of a unit key, checked; a relative path resolves against the spec's folder."""
    try:
        value = spec.coerce(key, value)
    except InputError as exc:
        raise InputError(f'{where}: {exc}') from None
    if spec.is_path and not Path(value).expanduser().is_absolute():
        value = str((base_dir / value).resolve())
    return value


def check_tests(entries, where='tests'):
    """
    Check a list of programme entries as a programme file is checked (keys, types, ranges,
    unique ids); returns copies with ``id`` set (``1``, ``2``... where none is given).
    """
    if not isinstance(entries, list) or not entries:
        raise InputError(f'{where}: expected a non-empty list of programme entries (test, '
                         f'initial_gv, droop, ...), got {_short(entries)}')
    return check_entries(entries, where)


def lanes_per_set(entries):
    """Runs one parameter set needs: one per test, one per period of a sine test."""
    return sum(len(e['periods']) if names_a_set(e['test']) else 1 for e in entries)


@dataclass
class SweepSpec:
    """A checked sweep: the base unit, tests, and the parameter values of every set."""

    name: str
    unit: UnitConfig                 # the base unit, fixed overrides (``set``) applied
    unit_file: object                # absolute path of ``unit``, or None (study unit)
    fixed: dict                      # the ``set`` overrides
    edition: str
    t_fme: float
    tests: list                      # checked programme entries (with ``id``)
    kind: str                        # 'grid' or 'sample'
    definition: dict                 # the grid axes or the sample, normalised
    columns: dict                    # dotted key -> list of values, one per set
    chunk_size: int
    source: str = ''
    description: str = ''

    def __len__(self):
        return len(next(iter(self.columns.values())))

    @property
    def keys(self):
        return list(self.columns)

    def set_values(self, index):
        """The overrides of set ``index`` (dotted key -> value)."""
        return {key: values[index] for key, values in self.columns.items()}

    def sets(self, start=0, stop=None):
        """The overrides of sets ``start`` to ``stop - 1``."""
        stop = len(self) if stop is None else min(stop, len(self))
        return [self.set_values(i) for i in range(start, stop)]

    def chunks(self):
        """``[(chunk index, first set, stop)]``."""
        n = len(self)
        return [(k, start, min(start + self.chunk_size, n))
                for k, start in enumerate(range(0, n, self.chunk_size))]

    def resolved(self):
        """The spec with every default filled in, as written to ``DIR/spec.yaml``."""
        unit_digest = hashlib.sha256(json.dumps(self.unit.to_dict(), sort_keys=True)
                                     .encode()).hexdigest()
        out = {'name': self.name}
        if self.description:
            out['description'] = self.description
        out.update({
            'unit': None if self.unit_file is None else str(self.unit_file),
            'set': dict(self.fixed),
            'edition': self.edition,
            't_fme': self.t_fme,
            'tests': [dict(e) for e in self.tests],
            self.kind: self.definition,
            'chunk_size': self.chunk_size,
            'resolved': {'sets': len(self), 'chunks': len(self.chunks()),
                         'lanes_per_set': lanes_per_set(self.tests),
                         'characteristic': str(self.unit.characteristic_path),
                         'unit_sha256': unit_digest,
                         'software': f'kaplan_fcr_ros {__version__}'},
        })
        return out


def load_spec(path):
    """Load and check a sweep spec file; raises InputError naming the file, key and value."""
    path = Path(path)
    data = safe_yaml.load(path, 'sweep spec')
    return parse_spec(data, path)


def parse_spec(data, path=None):
    """Check a spec given as a mapping (``path`` names it and anchors relative paths)."""
    where = f'sweep spec {path}' if path is not None else 'sweep spec'
    base_dir = Path(path).resolve().parent if path is not None else Path.cwd()
    if not isinstance(data, dict):
        raise InputError(f'{where}: expected a mapping with tests and a grid or a sample, got '
                         f'{_short(data)}')
    unknown = sorted(str(k) for k in data if k not in SPEC_KEYS)
    if unknown:
        raise InputError(f'{where}: unknown key(s) {", ".join(unknown)} (expected '
                         f'{", ".join(SPEC_KEYS)})')
    for key in ('name', 'description'):
        if key in data and not isinstance(data[key], (str, int)):
            raise InputError(f'{where}: {key} is {_short(data[key])}, expected a word')
    name = str(data.get('name', Path(path).stem if path is not None else 'sweep'))
    if not name or len(name) > 64 or not all(c.isalnum() or c in '._-' for c in name):
        raise InputError(f'{where}: name is {_short(name)}, expected letters, digits, ".", "_" '
                         'or "-" (it names the output folder), at most 64')

    unit_file = data.get('unit')
    if unit_file is not None:
        if not isinstance(unit_file, str) or not unit_file:
            raise InputError(f'{where}: unit is {_short(unit_file)}, expected a unit file name')
        unit_file = (base_dir / Path(unit_file).expanduser()).resolve()
        if not unit_file.is_file():
            raise InputError(f'{where}: unit {data["unit"]}: no such file ({unit_file})')
    unit = UnitConfig.load(unit_file)

    fixed = data.get('set') or {}
    if not isinstance(fixed, dict):
        raise InputError(f'{where}: set is {_short(fixed)}, expected a mapping of dotted unit '
                         'keys to values')
    fixed = {key: _coerce(f'{where}: set', key, _field(f'{where}: set', key), value, base_dir)
             for key, value in fixed.items()}
    if fixed:
        unit = unit.with_overrides(fixed)

    edition = str(data.get('edition', DEFAULT_EDITION))
    if edition not in available_editions():
        raise InputError(f'{where}: edition is {_short(data.get("edition"))}, expected one of '
                         f'{", ".join(available_editions())}')
    t_fme = data.get('t_fme', EvaluationSettings().t_fme_s)
    if not _is_number(t_fme) or not 0.0 <= float(t_fme) <= 60.0:
        raise InputError(f'{where}: t_fme is {_short(t_fme)}, expected a number of seconds '
                         'from 0 to 60')

    if ('tests' in data) == ('programme' in data):
        raise InputError(f'{where}: give either tests (a list of programme entries) or '
                         'programme (a programme file), not both or neither')
    if 'programme' in data:
        programme = data['programme']
        if not isinstance(programme, str) or not programme:
            raise InputError(f'{where}: programme is {_short(programme)}, expected a file name')
        tests = load_programme(base_dir / Path(programme).expanduser())[1]
    else:
        tests = check_tests(data['tests'], f'{where}: tests')

    if ('grid' in data) == ('sample' in data):
        raise InputError(f'{where}: give either grid or sample, not both or neither')
    if 'grid' in data:
        kind = 'grid'
        definition, columns = _grid(f'{where}: grid', data['grid'], base_dir)
    else:
        kind = 'sample'
        definition, columns = _sample(f'{where}: sample', data['sample'])
    overlap = sorted(set(columns) & set(fixed))
    if overlap:
        raise InputError(f'{where}: {", ".join(overlap)} given under set and under {kind}; '
                         'expected each key once')
    lanes = lanes_per_set(tests)
    default_chunk = max(1, min(MAX_CHUNK_SETS, CHUNK_LANES // lanes))
    chunk_size = data.get('chunk_size', default_chunk)
    chunk_size = _integer(where, 'chunk_size', chunk_size, 1, MAX_SETS)
    spec = SweepSpec(name, unit, unit_file, fixed, edition, float(t_fme), tests, kind,
                     definition, columns, chunk_size, str(path or ''),
                     str(data.get('description', '')))
    # Every set must make a valid unit (each value was checked; this checks them together).
    try:
        spec.unit.with_overrides(spec.set_values(0))
    except InputError as exc:
        raise InputError(f'{where}: set 0: {exc}') from None
    return spec


def _grid(where, grid, base_dir):
    if not isinstance(grid, dict) or not grid:
        raise InputError(f'{where}: expected a mapping of dotted unit keys to {{from, to, '
                         f'points}} or to a list of values, got {_short(grid)}')
    axes, definition = [], {}
    size = 1
    for key, axis in grid.items():
        spec = _field(where, key)
        here = f'{where}: {key}'
        if isinstance(axis, dict):
            if set(axis) != {'from', 'to', 'points'}:
                raise InputError(f'{here}: keys {", ".join(map(str, axis)) or "none"}, expected '
                                 'from, to and points (or a list of values)')
            if spec.kind is not float:
                raise InputError(f'{here}: {{from, to, points}} needs a numeric key; give a list '
                                 'of values')
            points = _integer(here, 'points', axis['points'], 2, MAX_POINTS)
            low = _coerce(here + ' (from)', key, spec, axis['from'], base_dir)
            high = _coerce(here + ' (to)', key, spec, axis['to'], base_dir)
            if low == high:
                raise InputError(f'{here}: from and to are both {low:g}; expected a range (or a '
                                 'list of one value)')
            values = [float(v) for v in np.linspace(low, high, points)]
            definition[key] = {'from': low, 'to': high, 'points': points}
        elif isinstance(axis, list):
            if not axis or len(axis) > MAX_POINTS:
                raise InputError(f'{here}: expected 1 to {MAX_POINTS} values, got '
                                 f'{len(axis)}')
            values = [_coerce(here, key, spec, v, base_dir) for v in axis]
            if len(set(values)) != len(values):
                raise InputError(f'{here}: {_short(axis)} lists a value twice')
            definition[key] = list(values)
        else:
            raise InputError(f'{here}: is {_short(axis)}, expected {{from, to, points}} or a '
                             'list of values')
        size *= len(values)
        if size > MAX_SETS:
            raise InputError(f'{where}: more than {MAX_SETS} sets; expected fewer points')
        axes.append((key, values))
    columns = {key: [] for key, _v in axes}
    for combo in itertools.product(*(values for _k, values in axes)):
        for (key, _v), value in zip(axes, combo):
            columns[key].append(value)
    return definition, columns


def _sample(where, sample):
    if not isinstance(sample, dict):
        raise InputError(f'{where}: expected a mapping with n, seed and parameters, got '
                         f'{_short(sample)}')
    unknown = sorted(str(k) for k in sample if k not in ('n', 'seed', 'parameters'))
    missing = [k for k in ('n', 'seed', 'parameters') if k not in sample]
    if unknown or missing:
        raise InputError(f'{where}: ' + '; '.join(
            ([f'unknown key(s) {", ".join(unknown)}'] if unknown else []) +
            ([f'missing {", ".join(missing)}'] if missing else [])) +
            ' (expected n, seed and parameters)')
    n = _integer(where, 'n', sample['n'], 1, MAX_SETS)
    seed = _integer(where, 'seed', sample['seed'], 0, 2 ** 63 - 1)
    parameters = sample['parameters']
    if not isinstance(parameters, dict) or not parameters:
        raise InputError(f'{where}: parameters is {_short(parameters)}, expected a mapping of '
                         'dotted unit keys to {uniform|normal|lognormal: [...]}')
    rng = np.random.default_rng(seed)
    definition = {'n': n, 'seed': seed, 'parameters': {}}
    columns = {}
    for key, dist in parameters.items():
        spec = _field(f'{where}: parameters', key)
        here = f'{where}: parameters: {key}'
        if spec.kind is not float:
            raise InputError(f'{here}: a sample needs a numeric key')
        if not isinstance(dist, dict):
            raise InputError(f'{here}: is {_short(dist)}, expected {{uniform|normal|lognormal: '
                             '[...]}')
        names = [k for k in dist if k in DISTRIBUTIONS]
        extra = sorted(str(k) for k in dist if k not in DISTRIBUTIONS and k != 'bounds')
        if len(names) != 1 or extra:
            raise InputError(f'{here}: keys {", ".join(map(str, dist)) or "none"}, expected one '
                             f'of {", ".join(DISTRIBUTIONS)} (and optionally bounds)')
        kind = names[0]
        args = _numbers(here, kind, dist[kind], 2)
        low_ok, high_ok = spec.minimum, spec.maximum
        if kind == 'uniform':
            if not args[0] < args[1]:
                raise InputError(f'{here}: uniform {args}: expected [low, high] with low < high')
            if 'bounds' in dist:
                raise InputError(f'{here}: bounds apply to normal and lognormal; a uniform '
                                 'has its own')
            for value in args:
                _coerce(here, key, spec, value, Path.cwd())
            values = rng.uniform(args[0], args[1], n)
            definition['parameters'][key] = {'uniform': args}
        else:
            if not args[1] > 0:
                raise InputError(f'{here}: {kind} {args}: expected a positive spread (second '
                                 'value)')
            draw = ((lambda m: rng.normal(args[0], args[1], m)) if kind == 'normal' else
                    (lambda m: rng.lognormal(args[0], args[1], m)))
            bounds = None
            if 'bounds' in dist:
                bounds = _numbers(here, 'bounds', dist['bounds'], 2)
                if not bounds[0] < bounds[1]:
                    raise InputError(f'{here}: bounds {bounds}: expected [low, high] with '
                                     'low < high')
                for value in bounds:
                    _coerce(here + ' (bounds)', key, spec, value, Path.cwd())
            values = draw(n)
            if bounds is not None:
                for _round in range(1000):
                    out = (values < bounds[0]) | (values > bounds[1])
                    if not out.any():
                        break
                    values[out] = draw(int(out.sum()))
                else:
                    raise InputError(f'{here}: bounds {bounds} hold too little of the '
                                     f'{kind} {args}; expected bounds around its bulk')
            else:
                out = (values < low_ok) | (values > high_ok)
                if out.any():
                    raise InputError(
                        f'{here}: {int(out.sum())} of {n} draws of {kind} {args} fall outside '
                        f'the allowed range [{low_ok:g}, {high_ok:g}] {spec.unit}; give '
                        'bounds: [low, high] to truncate it')
            definition['parameters'][key] = {kind: args}
            if bounds is not None:
                definition['parameters'][key]['bounds'] = bounds
        columns[key] = [float(v) for v in values]
    return definition, columns
