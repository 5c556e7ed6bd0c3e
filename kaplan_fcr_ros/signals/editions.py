"""Requirement editions as data (config/requirements/<edition>.yaml)."""

import math
from functools import lru_cache
from pathlib import Path

from .. import safe_yaml
from ..errors import InputError
from ..unit_config import PACKAGE_ROOT, _short

EDITIONS_DIR = PACKAGE_ROOT / 'config' / 'requirements'
DEFAULT_EDITION = '2025'


def available_editions():
    """Names of the shipped editions."""
    return sorted(p.stem for p in EDITIONS_DIR.glob('*.yaml'))


@lru_cache(maxsize=None)
def _load(path, stamp=None):
    # ``stamp`` (modification time and size) keys the cache: an edited file is read again.
    source = f'edition file {path}'
    data = safe_yaml.load(path, 'edition file')
    if Path(path).parent != EDITIONS_DIR.resolve():  # a user's file: the shipped ones' form
        template = _load(str(EDITIONS_DIR.resolve() / f'{DEFAULT_EDITION}.yaml'), None)
        if isinstance(data, dict) and 'required' not in data:
            # A copy made before editions stated their required test set: the shipped
            # default edition's applies (docs/requirements.md, "The required test set").
            data = dict(data, required=template['required'])
        check_edition(data, template, source)
    return data


def _what(template):
    if isinstance(template, bool):
        return 'true or false'
    if isinstance(template, (int, float)):
        return 'a number'
    if isinstance(template, str):
        return 'a word or number'
    if isinstance(template, dict):
        return 'a mapping'
    return 'a list'


def _fits(value, template):
    if isinstance(template, bool):
        return isinstance(value, bool)
    if isinstance(template, (int, float)):
        return isinstance(value, (int, float)) and not isinstance(value, bool) and \
            math.isfinite(value)
    if isinstance(template, str):
        return isinstance(value, (str, int, float)) and not isinstance(value, bool)
    return isinstance(value, type(template))


def check_edition(data, template, source='edition'):
    """
    Check an edition's data against the shipped edition ``template``: every key the template
    has is there, with a value of the same kind (a mapping, a list, a finite number, true or
    false, a word); a list's entries are checked against the template's entries (keys that
    every template entry has are required, the others optional). Raises InputError naming
    the file (``source``), the dotted key and what was expected. Extra keys are allowed.
    """
    _check_node(data, template, source, '')


def _check_node(value, template, source, key):
    here = f'{source}: {key}' if key else source
    if not _fits(value, template):
        raise InputError(f'{here} is {_short(value)}, expected {_what(template)}')
    if isinstance(template, dict):
        for name, sub in template.items():
            if name not in value:
                raise InputError(f'{source}: {key + "." if key else ""}{name} is missing '
                                 f'(expected {_what(sub)}, as in the {DEFAULT_EDITION} '
                                 'edition)')
            _check_node(value[name], sub, source, f'{key}.{name}' if key else str(name))
    elif isinstance(template, list) and template:
        if not value:
            raise InputError(f'{here} is empty, expected {_what(template[0])} entries')
        for i, item in enumerate(value):
            _check_item(item, template, source, f'{key}[{i}]')


def _check_item(item, template, source, key):
    if not all(isinstance(t, dict) for t in template):
        _check_node(item, template[0], source, key)
        return
    if not isinstance(item, dict):
        raise InputError(f'{source}: {key} is {_short(item)}, expected a mapping')
    required = set.intersection(*(set(t) for t in template))
    for name in sorted(required - set(item)):
        raise InputError(f'{source}: {key}.{name} is missing')
    for t in template:
        for name, sub in t.items():
            if name in item:
                _check_node(item[name], sub, source, f'{key}.{name}')


def load_edition(edition=DEFAULT_EDITION):
    """
    Return the edition's data (sequences, limits, power-system cases) as a dict.

    ``edition`` is a shipped name (``2023``, ``2025``) or a path to an edition YAML file.
    """
    edition = str(edition)
    path = Path(edition)
    if not path.suffix:
        path = EDITIONS_DIR / f'{edition}.yaml'
    if not path.is_file():
        raise InputError(f'edition {edition!r}: unknown, expected one of '
                         f'{", ".join(available_editions())} or a YAML file')
    stat = path.stat()
    return _load(str(path.resolve()), (stat.st_mtime_ns, stat.st_size))


def edition_limits(edition=DEFAULT_EDITION):
    """The edition's ``limits`` mapping."""
    return load_edition(edition)['limits']


def product_band(product, edition=DEFAULT_EDITION):
    """
    ``(start_hz, width_hz)`` of a product's linear band, as deviations from 50 Hz: FCR-N
    ``(0.0, 0.1)``, FCR-D ``(0.1, 0.4)`` (activation from 0.1 Hz, full at 0.5 Hz).
    ``edition``: a name, a path or an already loaded edition dict.
    """
    data = edition if isinstance(edition, dict) else load_edition(edition)
    bands = data.get('bands') or {}
    if product not in bands:
        raise ValueError(f'edition {edition}: no band for product {product!r} (has '
                         f'{", ".join(bands) or "none"})')
    band = bands[product]
    start, full = float(band['from_hz']), float(band['to_hz'])
    return start, full - start


def full_band_hz(edition=DEFAULT_EDITION):
    """Width of each product's linear band (Hz): ``{'fcr-n': 0.1, 'fcr-d-up': 0.4, ...}``."""
    data = edition if isinstance(edition, dict) else load_edition(edition)
    return {p: product_band(p, data)[1] for p in (data.get('bands') or {})}


def reduction_range(product, edition=DEFAULT_EDITION):
    """``(k_min, k_max)`` of the reduction factors of a product (``fcr-n`` or FCR-D)."""
    key = 'fcr-n' if product == 'fcr-n' else 'fcr-d'
    data = edition if isinstance(edition, dict) else load_edition(edition)
    red = data['limits']['reduction'][key]
    return float(red['min']), float(red.get('max', 1.0))


def required_sine_periods(product, mode_shift=True, edition=DEFAULT_EDITION):
    """
    The sine periods (s) a product's sine set must hold: every period of the edition's sine
    table; for FCR-D those of ``fcr_d_mode_shift_only_s`` only when the unit shifts modes
    (``mode_shift``). The one rule for the set's own note and for the completeness check.
    ``edition``: a name, a path or an already loaded edition dict.
    """
    data = edition if isinstance(edition, dict) else load_edition(edition)
    sine = data['sequences']['sine']
    wanted = [float(row['period_s']) for row in sine['periods']]
    if product != 'fcr-n' and not mode_shift:
        only = {float(x) for x in sine.get('fcr_d_mode_shift_only_s') or []}
        wanted = [p for p in wanted if p not in only]
    return wanted


def missing_sine_periods(product, periods, mode_shift=True, edition=DEFAULT_EDITION):
    """The :func:`required_sine_periods` not among ``periods`` (s, compared to the
    microsecond), in the table's order."""
    have = {round(float(p), 6) for p in periods}
    return [p for p in required_sine_periods(product, mode_shift, edition)
            if round(p, 6) not in have]
