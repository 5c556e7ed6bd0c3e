"""The :class:`Signal` record every test sequence and replay source returns."""

from dataclasses import dataclass, field

import numpy as np

from .. import DT


@dataclass
class Signal:
    """A frequency sequence: ``t`` (s), ``f`` (Hz) and its ``events``. Unpacks as ``t, f``."""

    t: np.ndarray
    f: np.ndarray
    events: dict = field(default_factory=dict)

    def __iter__(self):
        return iter((self.t, self.f))

    @property
    def duration_s(self):
        return len(self.t) * DT


#: The longest settle phase a run may have (s).
MAX_SETTLE_S = 600.0


def with_settle(signal, settle_s):
    """
    ``signal`` with a settle phase before it: its first frequency held for ``settle_s``
    seconds (whole ticks), every event time moved by as much (``windows``, ``ramps``,
    ``stationary_start_s``) and ``settle_s`` in the events. The whole ``signal`` for 0.
    """
    n = int(round(float(settle_s) / DT))
    if n <= 0 or not len(signal.f):
        return signal
    shift = n * DT
    f = np.concatenate([np.full(n, signal.f[0]), signal.f])
    t = np.arange(len(f)) * DT
    events = dict(signal.events)
    if isinstance(events.get('windows'), dict):
        events['windows'] = {name: (span[0] + shift, span[1] + shift) + tuple(span[2:])
                             for name, span in events['windows'].items()}
    if isinstance(events.get('ramps'), list):
        events['ramps'] = [{k: (v + shift if k in ('start_s', 'end_s', 'hold_until_s') else v)
                            for k, v in ramp.items()} for ramp in events['ramps']]
    if events.get('stationary_start_s') is not None:
        events['stationary_start_s'] = events['stationary_start_s'] + shift
    events['settle_s'] = shift
    return Signal(t, f, events)
