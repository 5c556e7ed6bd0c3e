"""
FCR governor: parallel PI-with-droop controllers on band-limited frequency errors.

docs/model.md, "Governor". One controller per product, each on its own band:

=========  ==========================  ==================================
column     controller                  input (Hz), divided by f_n for ``e``
=========  ==========================  ==================================
0          FCR-N                       ``clip(50 - f, -0.1, 0.1)``
1          FCR-D up                    ``clip(49.9 - f, 0, 0.4)``
2          FCR-D down                  ``-clip(f - 50.1, 0, 0.4)``
3          LFSM-U                      ``max(49.5 - f, 0)``
4          LFSM-O                      ``-max(f - 50.5, 0)``
=========  ==========================  ==================================

Each is ``y = (Kp + Ki/s)(e - Ep y)`` with ``Kp = K/Ep``, ``Ki = 1/(Ep T)``, so that
``y/e = (1/Ep)(K T s + 1)/((K + 1) T s + 1)``. State form: ``y = (Kp e + I)/(1 + K)`` and
``dI/dt = (e/Ep - I)/((1 + K) T)``, integrated exactly for ``e`` held over a step.

FCR-D mode shifting (per direction): performance mode (``T_feedback`` of the performance
tuning) switches on when the deviation crosses the threshold (0.2 Hz: an event, so a deviation
still held when a block expires does not switch it on again), stays on for at most
``max_on_s`` (10 s), then is blocked for ``block_s`` (300 s). Switching is bumpless: the
integrator is carried over (re-based only if the gain ``K`` differs between modes, so ``y``
is continuous).

Feedback variants (``feedback`` per lane):

* ``guide_vane``: ``Y* = clip(Y0 + sum y, 0, 1)``;
* ``active_power``: ``Y* = clip(Y0 + sum y + z, 0, 1)``, ``dz/dt = (sum y - dP)/T_P`` with
  ``dP`` the measured power change (pu of ``P_nom``) from the setpoint power;
* ``tabulated_guide_vane``: ``sum y`` is a desired power change (pu), mapped through the
  inverse of the steady-state cam power curve: ``Y* = P_cam^-1(P_cam(Y0) + sum y)``.
"""

from dataclasses import dataclass, fields

import numpy as np

from .. import F_NOMINAL
from ._lanes import lanes, stack, units_of

CONTROLLERS = ('fcr_n', 'fcr_d_up', 'fcr_d_down', 'lfsm_u', 'lfsm_o')
FEEDBACKS = ('guide_vane', 'active_power', 'tabulated_guide_vane')


_DIRECTION = np.array([1.0, -1.0])
_BAND_OFFSET = np.array([0.0, -0.1, 0.1, -0.5, 0.5])
_BAND_LOW = np.array([-0.1, 0.0, -0.4, 0.0, -np.inf])
_BAND_HIGH = np.array([0.1, 0.4, 0.0, np.inf, 0.0])


def band_errors(f):
    """Per-unit errors of the five controllers for frequencies ``f`` (n,) -> (n, 5)."""
    d = (F_NOMINAL - np.asarray(f, dtype=float))[..., None] + _BAND_OFFSET
    return np.minimum(np.maximum(d, _BAND_LOW), _BAND_HIGH) * (1.0 / F_NOMINAL)


def _interp_rows(x, xp, fp):
    """Row-wise linear interpolation: ``x`` (n,), ``xp`` and ``fp`` (n, m), xp increasing."""
    m = xp.shape[1]
    idx = np.clip((xp < x[:, None]).sum(axis=1), 1, m - 1)
    rows = np.arange(x.shape[0])
    x0, x1 = xp[rows, idx - 1], xp[rows, idx]
    y0, y1 = fp[rows, idx - 1], fp[rows, idx]
    w = np.clip((x - x0) / np.where(x1 > x0, x1 - x0, 1.0), 0.0, 1.0)
    return y0 + w * (y1 - y0)


@dataclass(frozen=True)
class GovernorParams:
    """
    The governor's per-lane parameters (the arguments of :class:`FcrGovernor` but ``n`` and
    ``dt``): the operating point (``setpoint_gv``, ``droop``, ``enabled``, ``mode_shift``),
    the unit file's ``governor.*`` keys and the cam power curve.
    """

    setpoint_gv: object
    droop: object
    enabled: object
    stability_gain: object
    stability_time_s: object
    performance_gain: object
    performance_time_s: object
    mode_shift: object
    threshold_hz: object
    max_on_s: object
    block_s: object
    feedback: object
    power_feedback_time_s: object
    cam_gv: object
    cam_power_pu: object

    @classmethod
    def from_unit(cls, units, setpoint_gv, droop, mode_shift, cam_gv, cam_power_pu):
        """
        From a unit (or one per lane) by key name, with the operating point given: load
        setpoint(s), droops (n, 5) or (5,) in ``CONTROLLERS`` order (0 = off), whether mode
        shifting is allowed, and the cam power curve.
        """
        units = units_of(units)
        droop = np.asarray(droop, dtype=float)
        return cls(
            setpoint_gv=setpoint_gv, droop=droop, enabled=droop > 0,
            stability_gain=stack(units, 'governor.stability.gain'),
            stability_time_s=stack(units, 'governor.stability.feedback_time_s'),
            performance_gain=stack(units, 'governor.performance.gain'),
            performance_time_s=stack(units, 'governor.performance.feedback_time_s'),
            mode_shift=mode_shift,
            threshold_hz=stack(units, 'governor.mode_shift.threshold_hz'),
            max_on_s=stack(units, 'governor.mode_shift.max_on_s'),
            block_s=stack(units, 'governor.mode_shift.block_s'),
            feedback=[u.get('governor.feedback') for u in units],
            power_feedback_time_s=stack(units, 'governor.power_feedback_time_s'),
            cam_gv=cam_gv, cam_power_pu=cam_power_pu)

    @classmethod
    def from_requests(cls, requests, models=None):
        """
        From run requests (``sim.runner.RunRequest``: ``unit`` and operating point ``op``),
        one lane each; ``models`` are their ``UnitModel`` (built when not given). The cam
        power curve is the first model's (the lanes of a batch share the characteristic).
        """
        requests = list(requests)
        if models is None:
            from .unit import UnitModel
            models = [UnitModel(r.unit) for r in requests]
        droops = np.array([m.controller_droops(r.op)[0] for r, m in zip(requests, models)])
        return cls.from_unit([r.unit for r in requests], [r.op.load_gv for r in requests],
                             droops, [r.op.mode_shift for r in requests], models[0].cam_gv,
                             models[0].cam_power_pu)

    def as_dict(self):
        return {f.name: getattr(self, f.name) for f in fields(self)}


class FcrGovernor:
    """
    Lane-parallel FCR governor.

    Parameters
    ----------
    n : int
        Lanes.
    setpoint_gv : scalar or (n,)
        Load setpoint ``Y0`` (GV opening at 50 Hz with no activation).
    droop : (n, 5) or (5,)
        ``Ep`` per controller (pu/pu), column order ``CONTROLLERS``.
    enabled : (n, 5) or (5,) bool
        Which controllers are active.
    stability_gain, stability_time_s, performance_gain, performance_time_s : scalar or (n,)
        ``K`` and ``T_feedback`` of both modes (FCR-N and LFSM always use stability values).
    mode_shift : scalar or (n,) bool
        Whether FCR-D performance-mode shifting is allowed.
    threshold_hz, max_on_s, block_s : scalar or (n,)
        Mode-shift rule.
    feedback : str or sequence of str
        Feedback variant per lane (``FEEDBACKS``).
    power_feedback_time_s : scalar or (n,)
        ``T_P`` of the active-power loop.
    cam_gv, cam_power_pu : (m,) and (n, m) or (m,)
        Steady-state cam power curve (increasing), for the active-power and tabulated variants.
    dt : float
        Step (s).
    """

    def __init__(self, n, setpoint_gv, droop, enabled, stability_gain, stability_time_s,
                 performance_gain, performance_time_s, mode_shift, threshold_hz, max_on_s,
                 block_s, feedback, power_feedback_time_s, cam_gv, cam_power_pu, dt):
        self.n = n
        self.dt = dt
        self.setpoint_gv = lanes(setpoint_gv, n, 'setpoint_gv')
        enabled = np.broadcast_to(np.asarray(enabled, dtype=bool), (n, 5)).copy()
        droop = np.broadcast_to(np.asarray(droop, dtype=float), (n, 5)).copy()
        bad = enabled & ~(droop > 0)
        if bad.any():
            lane, col = np.argwhere(bad)[0]
            raise ValueError(f'droop of {CONTROLLERS[col]}: expected > 0 pu for an active '
                             f'controller, got {droop[lane, col]:g} (lane {lane})')
        self.enabled = enabled
        self.droop = np.where(enabled, droop, 1.0)
        self._inverse_droop = np.where(enabled, 1.0 / self.droop, 0.0)
        k_stab = lanes(stability_gain, n, 'stability_gain')[:, None] * np.ones(5)
        t_stab = lanes(stability_time_s, n, 'stability_time_s')[:, None] * np.ones(5)
        k_perf, t_perf = k_stab.copy(), t_stab.copy()
        k_perf[:, 1:3] = lanes(performance_gain, n, 'performance_gain')[:, None]
        t_perf[:, 1:3] = lanes(performance_time_s, n, 'performance_time_s')[:, None]
        self._k = (k_stab, k_perf)
        self._decay = (np.exp(-dt / ((1.0 + k_stab) * t_stab)),
                       np.exp(-dt / ((1.0 + k_perf) * t_perf)))
        self.mode_shift = np.broadcast_to(np.asarray(mode_shift, dtype=bool), (n,)).copy()
        self.threshold_hz = lanes(threshold_hz, n, 'threshold_hz')
        self.max_on = np.rint(lanes(max_on_s, n, 'max_on_s') / dt).astype(np.int64)
        self.block = np.rint(lanes(block_s, n, 'block_s') / dt).astype(np.int64)
        if isinstance(feedback, str):
            feedback = [feedback] * n
        unknown = [f for f in feedback if f not in FEEDBACKS]
        if unknown or len(feedback) != n:
            raise ValueError(f'feedback: expected {n} of {", ".join(FEEDBACKS)}, got {feedback}')
        self.feedback = np.array([FEEDBACKS.index(f) for f in feedback])
        self.power_feedback_rate = dt / lanes(power_feedback_time_s, n, 'power_feedback_time_s')
        self.cam_gv = np.broadcast_to(np.asarray(cam_gv, dtype=float), (n, len(cam_gv)))
        self.cam_power = np.broadcast_to(np.asarray(cam_power_pu, dtype=float),
                                         self.cam_gv.shape)
        if np.any(np.diff(self.cam_power, axis=1) < 0):
            raise ValueError('cam_power_pu: expected a non-decreasing cam power curve')
        self._uses_cam = bool(np.any(self.feedback > 0))
        self.reset(np.full(n, F_NOMINAL))

    @classmethod
    def from_params(cls, params, n, dt):
        """A governor of ``n`` lanes from :class:`GovernorParams`."""
        return cls(n, dt=dt, **params.as_dict())

    # -- state -------------------------------------------------------------------------
    def reset(self, frequency_hz):
        """
        Steady state at ``frequency_hz`` (n,): integrators settled, modes off and unblocked.

        Returns the steady-state GV setpoint, at which the plant is to be initialised.
        """
        f = lanes(frequency_hz, self.n, 'frequency_hz')
        self.integrator = band_errors(f) * self._inverse_droop
        self.performance = np.zeros((self.n, 2), dtype=bool)
        self.on_since = np.zeros((self.n, 2), dtype=np.int64)
        self.blocked_until = np.zeros((self.n, 2), dtype=np.int64)
        self._beyond = self._deviation(f) >= self.threshold_hz[:, None] - 1e-9
        self._step = 0
        self.base_power = (_interp_rows(self.setpoint_gv, self.cam_gv, self.cam_power)
                           if self._uses_cam else np.zeros(self.n))
        dy = self.integrator.sum(axis=1)
        self.power_integral = np.zeros(self.n)
        self.output = dy
        if self._uses_cam:
            target = _interp_rows(self.base_power + dy, self.cam_power, self.cam_gv)
            ap = self.feedback == 1
            self.power_integral[ap] = (target - self.setpoint_gv - dy)[ap]
        self.setpoint = self._map(dy)
        return self.setpoint.copy()

    def _map(self, dy):
        u = self.setpoint_gv + dy
        if self._uses_cam:
            u = np.where(self.feedback == 1, u + self.power_integral, u)
            tab = self.feedback == 2
            if tab.any():
                mapped = _interp_rows(self.base_power + dy, self.cam_power, self.cam_gv)
                u = np.where(tab, mapped, u)
        return np.minimum(np.maximum(u, 0.0), 1.0)

    @staticmethod
    def _deviation(f):
        return (F_NOMINAL - f)[:, None] * _DIRECTION

    def _shift_modes(self, f):
        k = self._step
        beyond = self._deviation(f) >= self.threshold_hz[:, None] - 1e-9
        crossed = beyond & ~self._beyond
        self._beyond = beyond
        expire = self.performance & (k - self.on_since >= self.max_on[:, None])
        if expire.any():
            self.performance &= ~expire
            self.blocked_until = np.where(expire, k + self.block[:, None], self.blocked_until)
        start = (crossed & ~self.performance & self.mode_shift[:, None]
                 & (k >= self.blocked_until))
        if start.any():
            self.performance |= start
            self.on_since = np.where(start, k, self.on_since)
        return expire | start

    def step(self, frequency_hz, power_pu=None):
        """
        One step: frequency (n,) in Hz and, for active-power feedback, measured power (pu).

        Returns the GV setpoint (n,). ``performance`` holds the modes (n, 2): up, down.
        """
        f = np.asarray(frequency_hz, dtype=float)
        e_over_ep = band_errors(f) * self._inverse_droop
        switched = self._shift_modes(f)
        if self.performance.any():
            perf = np.zeros((self.n, 5), dtype=bool)
            perf[:, 1:3] = self.performance
            k = np.where(perf, self._k[1], self._k[0])
            decay = np.where(perf, self._decay[1], self._decay[0])
        else:
            perf = None
            k, decay = self._k[0], self._decay[0]
        if switched.any():
            # Bumpless: keep y continuous across a change of K (I unchanged if K is equal).
            perf_now = perf if perf is not None else np.zeros((self.n, 5), dtype=bool)
            k_old = np.where(perf_now, self._k[0], self._k[1])
            changed = np.zeros((self.n, 5), dtype=bool)
            changed[:, 1:3] = switched
            y_old = (k_old * e_over_ep + self.integrator) / (1.0 + k_old)
            rebased = y_old * (1.0 + k) - k * e_over_ep
            self.integrator = np.where(changed, rebased, self.integrator)
        y = (k * e_over_ep + self.integrator) / (1.0 + k)
        self.integrator = self.integrator * decay + (1.0 - decay) * e_over_ep
        dy = y.sum(axis=1)
        self.output = dy
        self.setpoint = self._map(dy)
        if self._uses_cam and power_pu is not None:
            ap = self.feedback == 1
            d_power = np.asarray(power_pu, dtype=float) - self.base_power
            self.power_integral = np.where(
                ap, self.power_integral + self.power_feedback_rate * (dy - d_power),
                self.power_integral)
        self._step += 1
        return self.setpoint
