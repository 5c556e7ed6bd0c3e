"""
The compiled core: the governor and plant of ``model/`` as numba functions on packed arrays.

The numpy blocks of :mod:`kaplan_fcr_ros.model` stay the readable reference; this module
steps the same equations (docs/model.md), one lane at a time, with no fastmath (IEEE double
results, same operation order as the numpy blocks). Parameters are taken from a built numpy
block (:func:`pack_governor`, :func:`pack_plant`), so every derived constant (``exp`` of the
time constants, delays in samples) is computed once, by numpy, for both engines.

Each side keeps its parameters and state in a few contiguous arrays, so one call from Python
is cheap (a node steps one lane per 10 ms message):

* governor: ``gf`` (n, NGF) float64 parameters and state, ``gi`` (n, NGI) int64 parameters and
  state, ``cam`` (rows, 2, m) the cam power curve (one row shared by all lanes, or one per lane);
* plant: ``pf`` (n, NPF) float64, ``pi`` (n, NPI) int64, ``ring`` (n, depth_gv + depth_runner)
  the servo delay lines, ``tables`` (101 * 101, 2) the characteristic and ``comb`` (6,) the
  combination polynomial (shared by all lanes).

``gov_lane_tick`` and ``plant_lane_tick`` are the tick protocol of one lane
(docs/architecture.md, "Stepped mode"; :mod:`.stepper`). The per-tick entry points
(``governor_tick``, ``plant_tick``) and the trajectory loop (``run_lanes``) call those very
functions, so a run stepped message by message on the graph and a whole trajectory in-process
give bit-identical numbers.

Compiled code is cached on disk (``cache=True``: next to this file, or under
``NUMBA_CACHE_DIR``; numba falls back to a user cache directory when the package directory is
read-only), so only the first run on a machine pays the compilation.
"""

import math

import numpy as np
import numba

from .. import F_NOMINAL
from ..model.characteristic import GRID
from ..model.waterway import G_MIN
from ..topics import SIGNAL_KEYS as TOPIC_SIGNALS

# -- governor layout ------------------------------------------------------------------------
G_Y0 = 0            # load setpoint Y0
G_INV_DROOP = 1     # 5: 1/Ep of active controllers, 0 otherwise
G_K_STAB = 6        # 5
G_K_PERF = 11       # 5
G_DEC_STAB = 16     # 5
G_DEC_PERF = 21     # 5
G_THRESHOLD = 26
G_PF_RATE = 27      # dt / T_P
G_RATED = 28        # rated power (MW): plant power (MW) -> pu
G_INTEGRATOR = 29   # 5
G_POWER_INT = 34
G_BASE_POWER = 35
G_OUTPUT = 36       # sum y
G_SETPOINT = 37     # Y*
NGF = 38

GI_FEEDBACK = 0
GI_MODE_SHIFT = 1
GI_MAX_ON = 2
GI_BLOCK = 3
GI_PERF = 4         # 2: up, down
GI_ON_SINCE = 6     # 2
GI_BLOCKED = 8      # 2
GI_BEYOND = 10      # 2
GI_STEP = 12
GI_TICKS = 13
NGI = 14

# -- plant layout ---------------------------------------------------------------------------
P_GV = 0            # gain, half backlash, half dead band, max open, max close (per step)
P_RU = 5            # the same for the runner servo
P_HEAD_RATIO = 10
P_RATED = 11
P_DT = 12
P_T_W = 13
P_FILTER = 14
P_GV_POS = 15
P_GV_MEAS = 16
P_RU_POS = 17
P_RU_MEAS = 18
P_FLOW = 19
P_GATE = 20
NPF = 21

PI_GV_DELAY = 0
PI_GV_DEPTH = 1
PI_RU_DELAY = 2
PI_RU_DEPTH = 3
PI_GV_K = 4         # k % depth of the GV delay line
PI_RU_K = 5
PI_TICKS = 6
NPI = 7

#: Order of the recorded signals in ``run_lanes`` (``slot`` is indexed by it; the kernel
#: writes them in this order, so the topics' order is checked here).
SIGNALS = ('frequency', 'gv_setpoint', 'performance_up', 'performance_down', 'gv_position',
           'runner_angle', 'power_mw', 'flow', 'head')
if TOPIC_SIGNALS != SIGNALS:
    raise ImportError(f'sim.kernel records {SIGNALS}, the topics give {TOPIC_SIGNALS}')



def njit(**options):
    """``numba.njit`` with ``cache=True`` where a cache directory is writable, else without."""
    def wrap(fn):
        try:
            return numba.njit(**options)(fn)
        except RuntimeError:  # no writable cache location (read-only install, no home)
            options.pop('cache', None)
            return numba.njit(**options)(fn)
    return wrap


_INV_F = 1.0 / F_NOMINAL
_LAST = GRID - 1
_NI = GRID - 2


# -- governor -------------------------------------------------------------------------------
@njit(cache=True, error_model='numpy', inline='always')
def _band(f, c):
    """Per-unit error of controller ``c`` (same operations as model.governor.band_errors)."""
    d = F_NOMINAL - f
    if c == 0:
        d = min(max(d + 0.0, -0.1), 0.1)
    elif c == 1:
        d = min(max(d + -0.1, 0.0), 0.4)
    elif c == 2:
        d = min(max(d + 0.1, -0.4), 0.0)
    elif c == 3:
        d = max(d + -0.5, 0.0)
    else:
        d = min(d + 0.5, 0.0)
    return d * _INV_F


@njit(cache=True, error_model='numpy', inline='always')
def _interp(x, cam, r, a, b):
    """``model.governor._interp_rows`` for one lane: ``x`` on row ``cam[r, a]`` -> ``cam[r, b]``."""
    m = cam.shape[2]
    idx = 0
    while idx < m and cam[r, a, idx] < x:
        idx += 1
    idx = min(max(idx, 1), m - 1)
    x0 = cam[r, a, idx - 1]
    x1 = cam[r, a, idx]
    den = x1 - x0 if x1 > x0 else 1.0
    w = min(max((x - x0) / den, 0.0), 1.0)
    y0 = cam[r, b, idx - 1]
    return y0 + w * (cam[r, b, idx] - y0)


@njit(cache=True, error_model='numpy', inline='always')
def _clip01(u):
    if u < 0.0:
        return 0.0
    if u > 1.0:
        return 1.0
    return u


@njit(cache=True, error_model='numpy', inline='always')
def _map(i, dy, gf, gi, cam, r):
    u = gf[i, G_Y0] + dy
    fb = gi[i, GI_FEEDBACK]
    if fb == 1:
        u = u + gf[i, G_POWER_INT]
    elif fb == 2:
        u = _interp(gf[i, G_BASE_POWER] + dy, cam, r, 1, 0)
    return _clip01(u)


@njit(cache=True, error_model='numpy', inline='always')
def _beyond(f, threshold, direction):
    dev = (F_NOMINAL - f) * (1.0 if direction == 0 else -1.0)
    return dev >= threshold - 1e-9


@njit(cache=True, error_model='numpy', inline='always')
def gov_reset(i, f, gf, gi, cam):
    """Steady state at ``f`` (``FcrGovernor.reset``); returns the setpoint."""
    r = i if cam.shape[0] > 1 else 0
    dy = 0.0
    for c in range(5):
        v = _band(f, c) * gf[i, G_INV_DROOP + c]
        gf[i, G_INTEGRATOR + c] = v
        dy = v if c == 0 else dy + v
    for d in range(2):
        gi[i, GI_PERF + d] = 0
        gi[i, GI_ON_SINCE + d] = 0
        gi[i, GI_BLOCKED + d] = 0
        gi[i, GI_BEYOND + d] = 1 if _beyond(f, gf[i, G_THRESHOLD], d) else 0
    gi[i, GI_STEP] = 0
    fb = gi[i, GI_FEEDBACK]
    base = _interp(gf[i, G_Y0], cam, r, 0, 1) if fb > 0 else 0.0
    gf[i, G_BASE_POWER] = base
    gf[i, G_POWER_INT] = 0.0
    gf[i, G_OUTPUT] = dy
    if fb == 1:
        target = _interp(base + dy, cam, r, 1, 0)
        gf[i, G_POWER_INT] = target - gf[i, G_Y0] - dy
    u = _map(i, dy, gf, gi, cam, r)
    gf[i, G_SETPOINT] = u
    return u


@njit(cache=True, error_model='numpy', inline='always')
def gov_step(i, f, power_pu, has_power, gf, gi, cam):
    """One governor step (``FcrGovernor.step``); returns the setpoint."""
    r = i if cam.shape[0] > 1 else 0
    k = gi[i, GI_STEP]
    # Mode shifting per direction (columns 1, 2 of the controllers).
    switched0 = False
    switched1 = False
    for d in range(2):
        beyond = _beyond(f, gf[i, G_THRESHOLD], d)
        crossed = beyond and gi[i, GI_BEYOND + d] == 0
        gi[i, GI_BEYOND + d] = 1 if beyond else 0
        perf = gi[i, GI_PERF + d] != 0
        expire = perf and (k - gi[i, GI_ON_SINCE + d] >= gi[i, GI_MAX_ON])
        if expire:
            perf = False
            gi[i, GI_BLOCKED + d] = k + gi[i, GI_BLOCK]
        start = (crossed and not perf and gi[i, GI_MODE_SHIFT] != 0
                 and k >= gi[i, GI_BLOCKED + d])
        if start:
            perf = True
            gi[i, GI_ON_SINCE + d] = k
        gi[i, GI_PERF + d] = 1 if perf else 0
        if d == 0:
            switched0 = expire or start
        else:
            switched1 = expire or start
    dy = 0.0
    for c in range(5):
        e = _band(f, c) * gf[i, G_INV_DROOP + c]
        perf = (c == 1 and gi[i, GI_PERF] != 0) or (c == 2 and gi[i, GI_PERF + 1] != 0)
        if perf:
            kk = gf[i, G_K_PERF + c]
            decay = gf[i, G_DEC_PERF + c]
            k_old = gf[i, G_K_STAB + c]
        else:
            kk = gf[i, G_K_STAB + c]
            decay = gf[i, G_DEC_STAB + c]
            k_old = gf[i, G_K_PERF + c]
        integ = gf[i, G_INTEGRATOR + c]
        if (c == 1 and switched0) or (c == 2 and switched1):
            # Bumpless: keep y continuous across a change of K.
            y_old = (k_old * e + integ) / (1.0 + k_old)
            integ = y_old * (1.0 + kk) - kk * e
        y = (kk * e + integ) / (1.0 + kk)
        gf[i, G_INTEGRATOR + c] = integ * decay + (1.0 - decay) * e
        dy = y if c == 0 else dy + y
    gf[i, G_OUTPUT] = dy
    u = _map(i, dy, gf, gi, cam, r)
    gf[i, G_SETPOINT] = u
    if has_power and gi[i, GI_FEEDBACK] == 1:
        d_power = power_pu - gf[i, G_BASE_POWER]
        gf[i, G_POWER_INT] = gf[i, G_POWER_INT] + gf[i, G_PF_RATE] * (dy - d_power)
    gi[i, GI_STEP] = k + 1
    return u


@njit(cache=True, error_model='numpy', inline='always')
def gov_lane_tick(i, f, power_mw, has_power, gf, gi, cam):
    """
    The governor's half of tick ``k`` for lane ``i``: settle at ``f`` on tick 0, then step
    with the plant's power of tick ``k - 1`` (MW, converted to pu; ignored at tick 0 or when
    ``has_power`` is false). Returns the setpoint; the modes are in ``gi[i, GI_PERF:+2]``.
    """
    if gi[i, GI_TICKS] == 0:
        gov_reset(i, f, gf, gi, cam)
        u = gov_step(i, f, 0.0, False, gf, gi, cam)
    else:
        u = gov_step(i, f, power_mw / gf[i, G_RATED], has_power, gf, gi, cam)
    gi[i, GI_TICKS] += 1
    return u


@njit(cache=True, error_model='numpy')
def governor_tick(f, power_mw, has_power, gf, gi, cam):
    """All lanes' governor tick: ``f`` and ``power_mw`` (n,); writes ``gf[:, G_SETPOINT]``."""
    for i in range(gf.shape[0]):
        gov_lane_tick(i, f[i], power_mw[i], has_power, gf, gi, cam)


# -- plant ----------------------------------------------------------------------------------
@njit(cache=True, error_model='numpy', inline='always')
def _cam(gv, comb):
    a = comb[0]
    for j in range(1, comb.shape[0]):
        a = a * gv + comb[j]
    return _clip01(a)


@njit(cache=True, error_model='numpy', inline='always')
def _gate(gv, alpha, head_ratio, tables):
    """``TurbineCharacteristic.power`` for one lane."""
    x = min(max(gv, 0.0), 1.0) * _LAST
    y = min(max(alpha, 0.0), 1.0) * _LAST
    ii = min(int(x), _NI)
    jj = min(int(y), _NI)
    fx = x - ii
    fy = y - jj
    base = ii * GRID + jj
    c00m, c00p = tables[base, 0], tables[base, 1]
    c01m, c01p = tables[base + 1, 0], tables[base + 1, 1]
    c10m, c10p = tables[base + GRID, 0], tables[base + GRID, 1]
    c11m, c11p = tables[base + GRID + 1, 0], tables[base + GRID + 1, 1]
    top_m = c00m + (c01m - c00m) * fy
    top_p = c00p + (c01p - c00p) * fy
    mp_m = top_m + (c10m + (c11m - c10m) * fy - top_m) * fx
    mp_p = top_p + (c10p + (c11p - c10p) * fy - top_p) * fx
    return max(mp_m * head_ratio + mp_p, 0.0)


@njit(cache=True, error_model='numpy', inline='always')
def _servo_step(i, setpoint, pf, pi, ring, par, pos, meas, col_delay, col_depth, col_k,
                offset):
    # The delay line of ``model.servo.Servo``: slot ``k % depth`` takes the setpoint, slot
    # ``(k - delay) % depth`` is read; ``col_k`` holds ``k % depth`` (no division per step).
    depth = pi[i, col_depth]
    w = pi[i, col_k]
    ring[i, offset + w] = setpoint
    rd = w - pi[i, col_delay]
    if rd < 0:
        rd += depth
    delayed = ring[i, offset + rd]
    w += 1
    pi[i, col_k] = 0 if w == depth else w
    position = pf[i, pos]
    error = delayed - position
    excess = abs(error) - pf[i, par + 2]
    error_db = math.copysign(excess, error) if excess > 0.0 else 0.0
    move = min(max(pf[i, par] * error_db, pf[i, par + 4]), pf[i, par + 3])
    position = min(max(position + move, 0.0), 1.0)
    pf[i, pos] = position
    half_bl = pf[i, par + 1]
    measured = min(max(pf[i, meas], position - half_bl), position + half_bl)
    pf[i, meas] = measured
    return measured


@njit(cache=True, error_model='numpy', inline='always')
def _servo_reset(i, position, pf, pi, ring, pos, meas, col_depth, col_k, offset):
    pf[i, pos] = position
    pf[i, meas] = position
    for j in range(pi[i, col_depth]):
        ring[i, offset + j] = position
    pi[i, col_k] = 0


@njit(cache=True, error_model='numpy', inline='always')
def plant_reset(i, u, pf, pi, ring, tables, comb):
    """Steady state at setpoint ``u`` (``KaplanPlant.reset``)."""
    _servo_reset(i, u, pf, pi, ring, P_GV_POS, P_GV_MEAS, PI_GV_DEPTH, PI_GV_K, 0)
    _servo_reset(i, _cam(pf[i, P_GV_MEAS], comb), pf, pi, ring, P_RU_POS, P_RU_MEAS,
                 PI_RU_DEPTH, PI_RU_K, pi[i, PI_GV_DEPTH])
    gate = max(_gate(pf[i, P_GV_MEAS], pf[i, P_RU_MEAS], pf[i, P_HEAD_RATIO], tables), G_MIN)
    pf[i, P_GATE] = gate
    pf[i, P_FLOW] = gate


@njit(cache=True, error_model='numpy', inline='always')
def plant_step(i, u, pf, pi, ring, tables, comb):
    """Advance one step with setpoint ``u`` (``KaplanPlant.step``)."""
    gv = _servo_step(i, u, pf, pi, ring, P_GV, P_GV_POS, P_GV_MEAS, PI_GV_DELAY, PI_GV_DEPTH,
                     PI_GV_K, 0)
    alpha = _servo_step(i, _cam(gv, comb), pf, pi, ring, P_RU, P_RU_POS, P_RU_MEAS,
                        PI_RU_DELAY, PI_RU_DEPTH, PI_RU_K, pi[i, PI_GV_DEPTH])
    gate_in = _gate(gv, alpha, pf[i, P_HEAD_RATIO], tables)
    g = pf[i, P_GATE]
    q0 = pf[i, P_FLOW] / g
    t = math.tanh(pf[i, P_DT] / (g * pf[i, P_T_W]))
    pf[i, P_FLOW] = g * (q0 + t) / (1.0 + q0 * t)
    pf[i, P_GATE] = max(g + pf[i, P_FILTER] * (gate_in - g), G_MIN)


@njit(cache=True, error_model='numpy', inline='always')
def plant_lane_tick(i, u, pf, pi, ring, tables, comb):
    """
    The plant's half of tick ``k`` for lane ``i``: settle at ``u`` on tick 0, take the
    outputs of tick ``k`` from the state, advance with ``u``. Returns
    ``(gv_position, runner_angle, flow, head, power_mw)``.
    """
    if pi[i, PI_TICKS] == 0:
        plant_reset(i, u, pf, pi, ring, tables, comb)
    flow = pf[i, P_FLOW]
    q = flow / pf[i, P_GATE]
    out = (pf[i, P_GV_MEAS], pf[i, P_RU_MEAS], flow, q * q, q * q * flow * pf[i, P_RATED])
    plant_step(i, u, pf, pi, ring, tables, comb)
    pi[i, PI_TICKS] += 1
    return out


@njit(cache=True, error_model='numpy')
def plant_settle(u, pf, pi, ring, tables, comb):
    """
    Every lane in steady state at setpoint ``u`` (n,) before its first tick, which then only
    takes the outputs and advances (``PI_TICKS`` counts this settling as one tick:
    ``sim/stepper.PlantSide`` subtracts it).
    """
    for i in range(pf.shape[0]):
        plant_reset(i, u[i], pf, pi, ring, tables, comb)
        pi[i, PI_TICKS] = 1


@njit(cache=True, error_model='numpy')
def plant_tick(u, pf, pi, ring, tables, comb, out):
    """All lanes' plant tick: setpoints ``u`` (n,); outputs into ``out`` (5, n)."""
    for i in range(pf.shape[0]):
        o = plant_lane_tick(i, u[i], pf, pi, ring, tables, comb)
        out[0, i] = o[0]
        out[1, i] = o[1]
        out[2, i] = o[2]
        out[3, i] = o[3]
        out[4, i] = o[4]


# -- trajectory -----------------------------------------------------------------------------
@njit(cache=True, error_model='numpy')
def run_lanes(k0, k1, freq, f_start, f_len, gf, gi, cam, pf, pi, ring, tables, comb,
              power_mw, rec, r_start, slot):
    """
    Ticks ``k0 .. k1 - 1`` of every lane, lane by lane (lanes are independent).

    Lane ``i`` reads its frequency ``freq[f_start[i] + k]`` and stops at its length
    ``f_len[i]``; ``power_mw`` (n,) carries the plant's power from one tick to the next.
    Signal ``s`` (``SIGNALS`` order) is written to ``rec[slot[s], r_start[i] + k]`` when
    ``slot[s] >= 0`` (signals not asked for are not stored).
    """
    s_f, s_u, s_up, s_dn = slot[0], slot[1], slot[2], slot[3]
    s_gv, s_ru, s_p, s_q, s_h = slot[4], slot[5], slot[6], slot[7], slot[8]
    for i in range(gf.shape[0]):
        end = min(k1, f_len[i])
        p = power_mw[i]
        for k in range(k0, end):
            f = freq[f_start[i] + k]
            u = gov_lane_tick(i, f, p, True, gf, gi, cam)
            o = plant_lane_tick(i, u, pf, pi, ring, tables, comb)
            p = o[4]
            j = r_start[i] + k
            if s_f >= 0:
                rec[s_f, j] = f
            if s_u >= 0:
                rec[s_u, j] = u
            if s_up >= 0:
                rec[s_up, j] = gi[i, GI_PERF]
            if s_dn >= 0:
                rec[s_dn, j] = gi[i, GI_PERF + 1]
            if s_gv >= 0:
                rec[s_gv, j] = o[0]
            if s_ru >= 0:
                rec[s_ru, j] = o[1]
            if s_q >= 0:
                rec[s_q, j] = o[2]
            if s_h >= 0:
                rec[s_h, j] = o[3]
            if s_p >= 0:
                rec[s_p, j] = o[4]
        power_mw[i] = p


# -- packing --------------------------------------------------------------------------------
def pack_governor(governor, rated_power_mw):
    """Parameters of a :class:`~kaplan_fcr_ros.model.governor.FcrGovernor` as ``(gf, gi, cam)``."""
    g = governor
    n = g.n
    gf = np.zeros((n, NGF))
    gi = np.zeros((n, NGI), dtype=np.int64)
    gf[:, G_Y0] = g.setpoint_gv
    gf[:, G_INV_DROOP:G_INV_DROOP + 5] = g._inverse_droop
    gf[:, G_K_STAB:G_K_STAB + 5] = g._k[0]
    gf[:, G_K_PERF:G_K_PERF + 5] = g._k[1]
    gf[:, G_DEC_STAB:G_DEC_STAB + 5] = g._decay[0]
    gf[:, G_DEC_PERF:G_DEC_PERF + 5] = g._decay[1]
    gf[:, G_THRESHOLD] = g.threshold_hz
    gf[:, G_PF_RATE] = g.power_feedback_rate
    gf[:, G_RATED] = np.broadcast_to(np.asarray(rated_power_mw, dtype=float), (n,))
    gi[:, GI_FEEDBACK] = g.feedback
    gi[:, GI_MODE_SHIFT] = g.mode_shift
    gi[:, GI_MAX_ON] = g.max_on
    gi[:, GI_BLOCK] = g.block
    shared = (g.cam_gv.strides[0] == 0 and g.cam_power.strides[0] == 0) or n == 1
    rows = 1 if shared else n
    cam = np.empty((rows, 2, g.cam_gv.shape[1]))
    cam[:, 0] = g.cam_gv[:rows]
    cam[:, 1] = g.cam_power[:rows]
    return gf, gi, cam


def pack_plant(plant):
    """Parameters of a :class:`~kaplan_fcr_ros.model.plant.KaplanPlant` as arrays."""
    n = plant.n
    pf = np.zeros((n, NPF))
    pi = np.zeros((n, NPI), dtype=np.int64)
    for col, servo in ((P_GV, plant.gv), (P_RU, plant.runner)):
        pf[:, col] = servo.gain
        pf[:, col + 1] = servo.half_backlash
        pf[:, col + 2] = servo.half_dead_band
        pf[:, col + 3] = servo.max_open
        pf[:, col + 4] = servo.max_close
    pf[:, P_HEAD_RATIO] = plant.head_ratio
    pf[:, P_RATED] = plant.rated_power_mw
    pf[:, P_DT] = plant.water.dt
    pf[:, P_T_W] = plant.water.t_w
    pf[:, P_FILTER] = plant.water.filter_gain
    pi[:, PI_GV_DELAY] = plant.gv.delay
    pi[:, PI_GV_DEPTH] = plant.gv._depth
    pi[:, PI_RU_DELAY] = plant.runner.delay
    pi[:, PI_RU_DEPTH] = plant.runner._depth
    ring = np.zeros((n, plant.gv._depth + plant.runner._depth))
    tables = np.ascontiguousarray(plant.characteristic._tables)
    comb = np.ascontiguousarray(plant.combination, dtype=float)
    return pf, pi, ring, tables, comb
