"""Output paths shared by the command line, the launcher and the programme."""

from pathlib import Path


def _candidates(parent, name):
    parent = Path(parent)
    yield parent / name
    i = 2
    while True:
        yield parent / f'{name}_{i}'
        i += 1


def unique_dir(parent, name):
    """A path ``parent/name`` that does not exist yet (``_2``, ``_3``... appended if needed)."""
    return next(c for c in _candidates(parent, name) if not c.exists())


def claim_dir(parent, name):
    """
    Create and return the empty directory ``parent/name`` (``_2``, ``_3``... appended if
    needed). Each candidate is taken with one ``mkdir``, so two runs at once never get the
    same directory (:func:`unique_dir` only looks, and both would pick the same name).
    """
    Path(parent).mkdir(parents=True, exist_ok=True)
    for candidate in _candidates(parent, name):
        try:
            candidate.mkdir()
            return candidate
        except FileExistsError:
            continue


__all__ = ['claim_dir', 'unique_dir']
