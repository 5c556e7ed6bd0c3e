"""Test frequency sequences of each requirements edition, and grid-frequency sources."""

from .catalog import TestSpec, parse_test
from .editions import load_edition
from .signal import Signal

__all__ = ['TestSpec', 'parse_test', 'load_edition', 'Signal']
