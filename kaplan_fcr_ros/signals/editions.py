"""Requirement editions as data (config/requirements/<edition>.yaml)."""

from functools import lru_cache
from pathlib import Path

import yaml

from ..unit_config import PACKAGE_ROOT

EDITIONS_DIR = PACKAGE_ROOT / 'config' / 'requirements'
DEFAULT_EDITION = '2025'


def available_editions():
    """Names of the shipped editions."""
    return sorted(p.stem for p in EDITIONS_DIR.glob('*.yaml'))


@lru_cache(maxsize=None)
def _load(path, stamp=None):
    # ``stamp`` (modification time and size) keys the cache: an edited file is read again.
    with open(path) as fh:
        return yaml.safe_load(fh)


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
        raise ValueError(f'edition {edition!r}: unknown, expected one of '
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
