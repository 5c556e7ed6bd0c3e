"""Test frequency sequences of each requirements edition, and grid-frequency sources."""

from .catalog import TestSpec, parse_test
from .editions import load_edition
from .sequences import Signal, build_signal

__all__ = ['TestSpec', 'parse_test', 'load_edition', 'Signal', 'build_signal']
