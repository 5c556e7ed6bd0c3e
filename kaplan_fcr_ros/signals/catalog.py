"""
The tests a run can perform, named as on the command line.

``fcr-n-step``, ``fcr-d-up-ramp``, ``fcr-d-down-ramp``, ``fcr-n-sine:PERIOD``,
``fcr-d-up-sine:PERIOD``, ``fcr-d-down-sine:PERIOD``, ``replay:PATH``.
"""

import math
from dataclasses import dataclass

from .. import PRODUCTS  # noqa: F401 (the package's products, importable from here)
from ..errors import InputError

KINDS = ('step', 'ramp', 'sine', 'replay')
#: Sine periods accepted (s): at least 100 samples of 10 ms per period, and at most a run of
#: a few hours (the TSOs' table goes from 10 s to 300 s).
MIN_PERIOD_S = 1.0
MAX_PERIOD_S = 1000.0


@dataclass(frozen=True)
class TestSpec:
    """What a test is: kind, product, sine period or replay source."""

    __test__ = False  # not a pytest class

    kind: str
    product: str
    period_s: float = 0.0
    source: str = ''

    @property
    def name(self):
        """The command-line name of the test."""
        if self.kind == 'replay':
            return f'replay:{self.source}'
        if self.kind == 'sine':
            return f'{self.product}-sine:{self.period_s:g}'
        return f'{self.product}-{self.kind}'

    @property
    def direction(self):
        """``up``, ``down`` or ``both`` (FCR-N, replay)."""
        return {'fcr-d-up': 'up', 'fcr-d-down': 'down'}.get(self.product, 'both')


def parse_test(text):
    """Parse a test name; raises ValueError naming what was expected."""
    text = str(text).strip()
    if len(text) > 4096 or '\x00' in text:
        raise InputError(f'test {text[:40]!r}...: expected a test name or replay:PATH')
    if text.startswith('replay:'):
        source = text[len('replay:'):]
        if not source:
            raise InputError("test 'replay:': expected replay:PATH to a bag or CSV")
        return TestSpec('replay', 'fcr-n', source=source)
    name, _, period = text.partition(':')
    for product in PRODUCTS:
        for kind in ('step', 'ramp', 'sine'):
            if name != f'{product}-{kind}':
                continue
            if kind == 'sine':
                try:
                    value = float(period)
                except ValueError:
                    raise InputError(f'test {text!r}: expected {name}:PERIOD with the period in '
                                     f's, e.g. {name}:40') from None
                if not (math.isfinite(value) and MIN_PERIOD_S <= value <= MAX_PERIOD_S):
                    raise InputError(f'test {text!r}: period {value:g} s, expected '
                                     f'{MIN_PERIOD_S:g} to {MAX_PERIOD_S:g} s')
                return TestSpec('sine', product, value)
            if period:
                raise InputError(f'test {text!r}: {name} takes no period')
            if kind == 'step' and product != 'fcr-n':
                break
            if kind == 'ramp' and product == 'fcr-n':
                break
            return TestSpec(kind, product)
    raise InputError(
        f'test {text!r}: expected one of fcr-n-step, fcr-d-up-ramp, fcr-d-down-ramp, '
        'fcr-n-sine:PERIOD, fcr-d-up-sine:PERIOD, fcr-d-down-sine:PERIOD, replay:PATH')
