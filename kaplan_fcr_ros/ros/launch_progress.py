"""
What a graph run says on stderr while it goes: the expected wall time up front, then the
ticks sent with the rate and an ETA, at most one line every few seconds.
"""

import sys
import time

from .. import DT
from ..progress import format_duration as _duration

#: Stepped-mode speed assumed for the up-front wall-time estimate (ticks per second, measured
#: on a 2-core machine with other load; the progress lines then give the measured rate).
STEPPED_TICKS_PER_S = {'single': 800.0, 'multi': 400.0}


class Progress:
    """Expected wall time up front, then progress with counts and an ETA (stderr, sparse)."""

    MIN_GAP_S = 5.0   # at most one line this often for the 10 % steps
    MAX_GAP_S = 30.0  # and at least this often (the injector reports every 30 s too)

    def __init__(self, request, mode, layout, enabled=True, stream=None, *, test=None,
                 ticks=None):
        """``request`` (a RunRequest) gives the test's name and ticks, or ``test`` and
        ``ticks`` do (a RunSpec launched as given)."""
        self.enabled = enabled
        self.stream = stream or sys.stderr
        self.test = test if test is not None else request.test.name
        self.ticks = ticks if ticks is not None else len(request.signal.f)
        self.mode = mode
        self.layout = layout
        self.printed_at = None
        self.lines = 0

    def expected_wall_s(self):
        if self.mode == 'realtime':
            return self.ticks * DT
        return self.ticks / STEPPED_TICKS_PER_S[self.layout]

    def say(self, text):
        if self.enabled:
            print(text, file=self.stream, flush=True)
            self.lines += 1

    def announce(self):
        sim_s = self.ticks * DT
        how = ('real time' if self.mode == 'realtime' else
               f'stepped {self.layout}, estimated at {STEPPED_TICKS_PER_S[self.layout]:g} '
               'ticks/s')
        self.say(f'{self.test}: {self.ticks} ticks ({_duration(sim_s)} of signal); expected '
                 f'wall time about {_duration(self.expected_wall_s())} ({how})')
        self.printed_at = time.monotonic()

    def update(self, status):
        sent, elapsed = status.get('sent'), status.get('elapsed_s')
        if not isinstance(sent, int) or not isinstance(elapsed, (int, float)) or sent <= 0:
            return
        now = time.monotonic()
        gap = now - (self.printed_at or 0.0)
        step = status.get('sent', 0) * 10 // max(1, self.ticks)
        if gap < self.MIN_GAP_S or (gap < self.MAX_GAP_S and step == getattr(self, 'step', -1)):
            return
        self.step = step
        rate = sent / elapsed if elapsed > 0 else 0.0
        eta = (self.ticks - sent) / rate if rate > 0 else float('nan')
        self.say(f'{self.test}: {sent}/{self.ticks} ticks ({100.0 * sent / self.ticks:.0f} %), '
                 f'{_duration(elapsed)} elapsed, {rate:.0f} ticks/s, ETA {_duration(eta)}')
        self.printed_at = now


__all__ = ['Progress', 'STEPPED_TICKS_PER_S']
