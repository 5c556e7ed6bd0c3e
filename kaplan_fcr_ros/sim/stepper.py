"""
The lockstep tick protocol, written once (docs/architecture.md, "Stepped mode").

Tick ``k`` (time ``k * 10 ms``):

1. the injector emits ``f_k``;
2. the governor answers ``Y*_k``. At tick 0 it first settles at ``f_0`` (its own steady
   state) and has no plant feedback; from tick 1 on it uses the plant's power of tick
   ``k - 1``, converted from MW (as published on ``plant/power``) to pu of the rated power;
3. the plant, at its first setpoint, settles at it (steady state), unless it was settled
   before (:meth:`PlantSide.settle`: the graph's plant starts at the operating point,
   whatever its governor sends first); it then gives its outputs of tick ``k`` (Moore form:
   from state only; power in MW) and advances with ``Y*_k``.

Everything that runs the model goes through :class:`GovernorSide` and :class:`PlantSide`:
the in-process runner (:class:`Lockstep` over a whole batch), the governor and plant nodes
(one side each, one lane) and ``check-governor`` (the plant side). The power crosses from
plant to governor in MW in every path, so the graph and the in-process run compute the same
floating-point numbers.

Both sides step the compiled core (:mod:`.kernel`), built from the parameters of the numpy
blocks of ``model/`` they are given; one tick at a time (``tick``) and a whole trajectory
(:meth:`Lockstep.run`, :meth:`Lockstep.run_signals`) call the same compiled lane functions,
so their results are bit-identical. ``compiled=False`` steps the numpy blocks themselves
(the readable reference, used by the tests and the benchmark).
"""

import numpy as np

from ..topics import SIGNAL_KEYS
from .lanes import build_lanes
from .notice import compiling_notice

#: Plant outputs of one tick, in publishing order (``plant/power`` last).
PLANT_OUTPUTS = ('gv_position', 'runner_angle', 'flow', 'head', 'power_mw')

#: Everything a trajectory records per tick, in topic order (the keys of topics.SIGNAL_TOPICS).
SIGNALS = SIGNAL_KEYS


def _kernel():
    """The compiled core, imported on first use (numba's import takes a while)."""
    from . import kernel
    return kernel

#: Lane-steps per compiled call of a trajectory between two progress reports.
_CHUNK_LANE_STEPS = 4_000_000


class GovernorSide:
    """
    The governor's half of the protocol, for ``n`` lanes of a governor block.

    Compiled (the default), the block only supplies the parameters: the state lives in the
    packed arrays ``gf``, ``gi`` and the block's own state is not advanced.
    """

    def __init__(self, governor, rated_power_mw, compiled=True):
        self.governor = governor
        self.rated_power_mw = np.broadcast_to(np.asarray(rated_power_mw, dtype=float),
                                              (governor.n,)).copy()
        self.compiled = bool(compiled)
        self._ticks = 0
        self._settled = 0  # 1 once settle() set the start state (the kernel counts it a tick)
        if self.compiled:
            self._k = _k = _kernel()
            self.gf, self.gi, self.cam = _k.pack_governor(governor, self.rated_power_mw)
            self._no_power = np.zeros(governor.n)

    @classmethod
    def from_requests(cls, requests, compiled=True):
        """The governor side of run requests (``sim.runner.RunRequest``), one lane each."""
        governor, plant, _models = build_lanes(list(requests))
        return cls(governor, plant.rated_power_mw, compiled)

    @property
    def ticks(self):
        """Ticks answered so far."""
        return int(self.gi[0, self._k.GI_TICKS]) if self.compiled else self._ticks

    def warm(self):
        """
        Load (or, on a machine's first use, compile) the compiled tick now, on scratch copies
        of the state, so that a node's first tick answers within its watchdog.
        """
        if self.compiled:
            f = np.full(self.governor.n, 50.0)
            with compiling_notice(self._k.governor_tick):
                self._k.governor_tick(f, self._no_power, False, self.gf.copy(),
                                      self.gi.copy(), self.cam)
        return self

    @property
    def uses_power(self):
        """Whether any lane needs the plant's power (active-power feedback)."""
        return bool(np.any(self.governor.feedback == 1))

    def tick(self, frequency_hz, power_mw=None):
        """
        Answer tick ``k``: frequency (n,) in Hz and the plant's power of tick ``k - 1`` (n,)
        in MW (ignored at tick 0). Returns ``(setpoint (n,), performance (n, 2))``.
        """
        if self.compiled:
            _k = self._k
            f = np.ascontiguousarray(frequency_hz, dtype=float).reshape(-1)
            if power_mw is None:
                _k.governor_tick(f, self._no_power, False, self.gf, self.gi, self.cam)
            else:
                p = np.ascontiguousarray(power_mw, dtype=float).reshape(-1)
                _k.governor_tick(f, p, True, self.gf, self.gi, self.cam)
            return (self.gf[:, _k.G_SETPOINT].copy(),
                    self.gi[:, _k.GI_PERF:_k.GI_PERF + 2] != 0)
        f = np.asarray(frequency_hz, dtype=float)
        if self._ticks == 0:
            self.governor.reset(f)
            feedback = None
        else:
            feedback = (None if power_mw is None
                        else np.asarray(power_mw, dtype=float) / self.rated_power_mw)
        u = self.governor.step(f, feedback)
        self._ticks += 1
        return u, self.governor.performance


class PlantSide:
    """
    The plant's half of the protocol, for ``n`` lanes of a plant block.

    Compiled (the default), the block only supplies the parameters: the state lives in the
    packed arrays ``pf``, ``pi``, ``ring`` and the block's own state is not advanced.
    """

    def __init__(self, plant, compiled=True):
        self.plant = plant
        self.compiled = bool(compiled)
        self._ticks = 0
        self._settled = 0  # 1 once settle() set the start state (the kernel counts it a tick)
        if self.compiled:
            self._k = _k = _kernel()
            self.pf, self.pi, self.ring, self.tables, self.comb = _k.pack_plant(plant)
            self._out = np.empty((5, plant.n))

    @classmethod
    def from_requests(cls, requests, compiled=True):
        """The plant side of run requests (``sim.runner.RunRequest``), one lane each."""
        _governor, plant, _models = build_lanes(list(requests))
        return cls(plant, compiled)

    def warm(self):
        """Load (or compile) the compiled tick now, on scratch copies of the state."""
        if self.compiled:
            u = np.full(self.plant.n, 0.5)
            with compiling_notice(self._k.plant_tick):
                self._k.plant_tick(u, self.pf.copy(), self.pi.copy(), self.ring.copy(),
                                   self.tables, self.comb, np.empty_like(self._out))
                self._k.plant_settle(u, self.pf.copy(), self.pi.copy(), self.ring.copy(),
                                     self.tables, self.comb)
        return self

    def settle(self, setpoint):
        """
        Start in the steady state at ``setpoint`` (n,), before the first tick (which then
        does not settle at its own setpoint): the graph's plant starts at the run's
        operating point (``sim.lanes.start_setpoint``), whatever the governor sends first.
        """
        u = np.ascontiguousarray(setpoint, dtype=float).reshape(-1)
        if self.ticks:
            raise RuntimeError('PlantSide.settle: the plant has ticked already')
        if self.compiled:
            self._k.plant_settle(u, self.pf, self.pi, self.ring, self.tables, self.comb)
            self._settled = 1
        else:
            self.plant.reset(u)
            self._settled = 1
        return self

    @property
    def ticks(self):
        """Setpoints answered so far."""
        if self.compiled:
            return int(self.pi[0, self._k.PI_TICKS]) - self._settled
        return self._ticks

    def tick(self, setpoint):
        """
        Answer setpoint ``Y*_k`` (n,): settle at it on the first tick, return the outputs of
        tick ``k`` (dict of (n,) arrays, ``PLANT_OUTPUTS``), then advance with it.
        """
        if self.compiled:
            _k = self._k
            u = np.ascontiguousarray(setpoint, dtype=float).reshape(-1)
            out = self._out
            _k.plant_tick(u, self.pf, self.pi, self.ring, self.tables, self.comb, out)
            return {'gv_position': out[0].copy(), 'runner_angle': out[1].copy(),
                    'flow': out[2].copy(), 'head': out[3].copy(), 'power_mw': out[4].copy()}
        u = np.asarray(setpoint, dtype=float)
        plant = self.plant
        if self._ticks == 0 and not self._settled:
            plant.reset(u)
        out = {'gv_position': plant.gv.measured.copy(),
               'runner_angle': plant.runner.measured.copy(),
               'flow': plant.water.flow.copy(),
               'head': plant.water.head(),
               'power_mw': plant.water.power() * plant.rated_power_mw}
        plant.step(u)
        self._ticks += 1
        return out


class Lockstep:
    """Both halves in one process: injector -> governor -> plant, tick by tick."""

    def __init__(self, governor, plant, compiled=True):
        self.governor = GovernorSide(governor, plant.rated_power_mw, compiled)
        self.plant = PlantSide(plant, compiled)
        self.compiled = bool(compiled)
        self.power_mw = None

    @classmethod
    def from_requests(cls, requests, compiled=True):
        """Governor and plant of run requests (``sim.runner.RunRequest``), one lane each."""
        governor, plant, _models = build_lanes(list(requests))
        return cls(governor, plant, compiled)

    def tick(self, frequency_hz):
        """One tick; returns ``(setpoint, performance (n, 2), plant outputs)``."""
        u, performance = self.governor.tick(frequency_hz, self.power_mw)
        out = self.plant.tick(u)
        self.power_mw = out['power_mw']
        return u, performance, out

    def run(self, freq, rec, progress=None):
        """
        Run the whole frequency trajectory ``freq`` (steps, n), writing every tick into the
        ``(steps, n)`` arrays of ``rec`` (keys: some or all of ``SIGNALS``: ``frequency``,
        ``gv_setpoint``, ``performance_up``, ``performance_down`` and ``PLANT_OUTPUTS``).
        ``progress(k)`` is called every 2000 ticks (compiled: between compiled chunks).
        """
        freq = np.asarray(freq, dtype=float)
        steps, n = freq.shape
        if not self.compiled:
            self._run_reference(freq, rec, progress)
            return
        keep = [name for name in SIGNALS if name in rec]
        buf, slot, starts = self.run_signals(list(np.ascontiguousarray(freq.T)), keep,
                                             progress)
        for name in keep:
            rec[name][:] = buf[slot[SIGNALS.index(name)]].reshape(n, steps).T

    def run_signals(self, signals, keep=SIGNALS, progress=None):
        """
        Run lane ``i`` over its own frequency signal ``signals[i]`` (1-D, Hz) to its end, all
        in compiled code (lanes may differ in length; repeated signal objects are stored
        once). Only the signals named in ``keep`` are stored.

        Returns ``(buf, slot, starts)``: lane ``i``'s signal ``name`` is
        ``buf[slot[SIGNALS.index(name)], starts[i]:starts[i] + len(signals[i])]``.
        ``progress(k)`` is called with the tick reached between compiled chunks.
        """
        if not self.compiled:
            raise ValueError('run_signals: needs the compiled core (compiled=True)')
        gov, plant = self.governor, self.plant
        n = gov.gf.shape[0]
        if len(signals) != n:
            raise ValueError(f'run_signals: {len(signals)} signals for {n} lanes')
        unique, f_start = {}, np.empty(n, dtype=np.int64)
        parts, offset = [], 0
        for i, s in enumerate(signals):
            key = id(s)
            if key not in unique:
                arr = np.ascontiguousarray(s, dtype=float).reshape(-1)
                unique[key] = (offset, s)
                parts.append(arr)
                offset += arr.shape[0]
            f_start[i] = unique[key][0]
        f_all = np.concatenate(parts) if parts else np.empty(0)
        f_len = np.array([len(s) for s in signals], dtype=np.int64)
        r_start = np.concatenate([[0], np.cumsum(f_len)[:-1]]).astype(np.int64)
        slot = np.full(len(SIGNALS), -1, dtype=np.int64)
        for j, name in enumerate(keep):
            slot[SIGNALS.index(name)] = j
        buf = np.empty((len(keep), int(f_len.sum())))
        power = (np.zeros(n) if self.power_mw is None
                 else np.array(self.power_mw, dtype=float))
        k0 = min(gov.ticks, plant.ticks)
        steps = int(f_len.max()) if n else 0
        chunk = max(2000, _CHUNK_LANE_STEPS // max(n, 1) // 2000 * 2000)
        k = k0
        while k < steps:
            if progress is not None:
                progress(k)
            k1 = min(steps, k + chunk)
            run_lanes = _kernel().run_lanes
            with compiling_notice(run_lanes):
                run_lanes(k, k1, f_all, f_start, f_len, gov.gf, gov.gi, gov.cam, plant.pf,
                          plant.pi, plant.ring, plant.tables, plant.comb, power, buf, r_start,
                          slot)
            k = k1
        self.power_mw = power
        return buf, slot, r_start

    def _run_reference(self, freq, rec, progress):
        outs = [(rec[name], name) for name in PLANT_OUTPUTS if name in rec]
        gov_rec = [(rec[name], j) for j, name in
                   enumerate(('frequency', 'gv_setpoint', 'performance_up',
                              'performance_down')) if name in rec]
        for k in range(freq.shape[0]):
            f = freq[k]
            u, performance, out = self.tick(f)
            values = (f, u, performance[:, 0], performance[:, 1])
            for target, j in gov_rec:
                target[k] = values[j]
            for target, name in outs:
                target[k] = out[name]
            if progress is not None and not k % 2000:
                progress(k)
