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
