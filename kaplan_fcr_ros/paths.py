"""Output paths shared by the command line, the launcher and the programme."""

from pathlib import Path


def unique_dir(parent, name):
    """A path ``parent/name`` that does not exist yet (``_2``, ``_3``... appended if needed)."""
    parent = Path(parent)
    candidate = parent / name
    i = 2
    while candidate.exists():
        candidate = parent / f'{name}_{i}'
        i += 1
    return candidate


__all__ = ['unique_dir']
