"""
The soft PLC's governor: the FCR-N PI-with-droop of the bench's model, on a fixed scan.

``y = (Kp + Ki/s)(e - Ep y)`` with ``e = clip(50 - f, -0.1, 0.1) / 50``, ``Kp = K/Ep`` and
``Ki = 1/(Ep T)`` (docs/model.md, "Governor", FCR-N column), integrated exactly for ``e``
held over one scan: ``y = (K e/Ep + I)/(1 + K)``, ``I <- I d + (1 - d) e/Ep`` with
``d = exp(-scan/((1 + K) T))``. The GV setpoint is ``clip(Y0 + y, 0, 1)``. Its static droop is
``Ep`` on the GV basis (0.1 Hz off nominal moves the setpoint by ``0.002/Ep``). The defaults
are the study unit's FCR-N tuning (``governor.stability``); test_plc holds the soft PLC equal
to the model governor's FCR-N path with guide-vane feedback.
"""

import math

from .. import F_NOMINAL


class PiDroop:
    """FCR-N PI-droop; ``step(f)`` once per scan gives the GV setpoint (pu)."""

    def __init__(self, load_gv=0.6, droop=0.04, gain=0.25, feedback_time_s=31.0,
                 scan_s=0.01, enabled=True):
        if not droop > 0:
            raise ValueError(f'droop {droop!r}: expected a number > 0 (0.04 = 4 %)')
        self.load_gv = float(load_gv)
        self.droop = float(droop)
        self.gain = float(gain)
        self.feedback_time_s = float(feedback_time_s)
        self.scan_s = float(scan_s)
        self.enabled = bool(enabled)
        self.decay = math.exp(-self.scan_s / ((1.0 + self.gain) * self.feedback_time_s))
        self.integrator = 0.0
        self.output = 0.0

    def step(self, frequency_hz):
        f = float(frequency_hz)
        if not self.enabled or not math.isfinite(f):
            e_over_ep = 0.0
        else:
            e_over_ep = max(-0.1, min(0.1, F_NOMINAL - f)) / F_NOMINAL / self.droop
        self.output = (self.gain * e_over_ep + self.integrator) / (1.0 + self.gain)
        self.integrator = self.integrator * self.decay + (1.0 - self.decay) * e_over_ep
        return max(0.0, min(1.0, self.load_gv + self.output))
