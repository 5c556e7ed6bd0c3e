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
def _load(path):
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
    return _load(str(path.resolve()))
