"""Test frequency sequences of each requirements edition, and grid-frequency sources."""

from .catalog import TestSpec, parse_test
from .editions import load_edition
from .signal import Signal

__all__ = ['TestSpec', 'parse_test', 'load_edition', 'Signal', 'build_signal']


def __getattr__(name):
    # ``build_signal`` moved to kaplan_fcr_ros.kinds (it dispatches on the test kind, which
    # sits above signals/); the old name is resolved on first use.
    if name == 'build_signal':
        from ..kinds import build_signal
        return build_signal
    raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
