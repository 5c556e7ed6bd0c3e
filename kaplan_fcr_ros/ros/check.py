"""
``kaplan-fcr check-governor``: a conformance test of the governor contract against whatever
governor is on the graph (built-in or a user's node).

The checker plays injector and plant (the shipped study unit on the lockstep stepper's plant
side, sim/stepper.PlantSide, so governors that use power feedback see realistic values): it
sends frequency in lockstep, one message at a time, with ``clock`` before each, and hands the
governor an operating point (``run/operating_point``, as a run does) for each product it
checks. It reports what is wrong: no answer, more or fewer than one setpoint per frequency
message, NaN, setpoints outside [0, 1], a start away from the operating point handed, a
response of the wrong sign, a static droop other than the one handed, an FCR-N dead band, an
FCR-D response inside its threshold, performance-mode topics out of step or on where FCR-D
is off, a tick echo that is not the message's tick. A governor whose setpoint saturates
(stops at a limit of its own while the frequency still moves, or sits at 0 or 1 pu) is said
so (``saturated``, notes: a limit is no fault, but the droop and the FCR-D response are then
the limit's; see ``saturation``).

Each product is a phase (sim time, 10 ms per message), opened by its operating point (the
study's FCR-N step test's, or the FCR-D ramp test's of that direction: FCR-N off, FCR-D on),
the tick count starting again at 0 as in a run:

- **fcr-n**: 50.0 Hz for 3 s (the start, judged against the operating point's ``initial_gv``
  when the governor reads ``run/operating_point``); 49.99 Hz (the dead-band probe), 49.9 Hz
  and 50.1 Hz, each held until the setpoint has settled; a ramp to 49.5 Hz in 2 s and 2 s
  there (where a governor limited at the FCR-N band shows it). Sign and static droop from
  the 49.9 and 50.1 Hz levels; the dead band from the 49.99 Hz level against that droop line;
- **fcr-d-up** / **fcr-d-down**: 50.0 Hz for 3 s; 5 s 20 mHz inside the threshold (49.92 /
  50.08 Hz: no movement beyond ``THRESHOLD_PU``); 49.7 / 50.3 Hz held until settled: sign
  and static droop on the deviation beyond the threshold (0.2 Hz);
- at the end, 50.0 Hz (the first phase's operating point handed again) until the setpoint is
  back at its starting value (within ``RESTORE_FRACTION`` of the measured half-step, at
  least ``RESTORE_ABS_PU``) and steady, at most ``restore_max_s``: the governor then leaves the
  check in the steady state it started from, so a test run right after it gives what a
  freshly started governor gives. The tolerance is tight (1e-5 pu for a 4 % droop): a slow
  governor answering a short sine period moves its setpoint by less than the servo's
  backlash, and there a leftover of 0.005 pu turns the measured phase by tens of degrees.

A hold ends when the setpoint's 1 s mean has moved by at most ``SETTLE_FRACTION`` of the step
so far (or ``SETTLE_ABS_PU``) over ``SETTLE_WINDOW_S``, or earlier, when the level a
first-order approach tends to (Aitken's extrapolation of three 1 s means ``SETTLE_GAP_S``
apart) is the same, to that tolerance, as ``SETTLE_GAP_S`` before: that level is then the one
judged. A PI governor with a 31 s ``T_feedback`` is judged after about 16 s of a hold instead
of three minutes; a governor whose approach is not first order simply holds longer (at most
``hold_max_s``).
"""

import json
import math
import time
import uuid

import numpy as np
import rclpy
from rclpy.duration import Duration
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Bool, Float64, String

from .. import DT, F_NOMINAL
from ..core.contract import PROBE_S, ContractBroken, OneForOne, qos_problems
from ..topics import (CLOCK_TOPIC, FREQUENCY, GOVERNOR_TICK, GV_POSITION, GV_SETPOINT,
                      OPERATING_POINT, PERF_DOWN, PERF_UP, POWER, absolute)
from .common import clock_tick, endpoints, localhost_only, qos, tick_clock

#: The fixed parts of the FCR-N phase: (duration s, start Hz, end Hz).
START = (3.0, 50.0, 50.0)
FCR_D_PART = ((2.0, 49.9, 49.5), (2.0, 49.5, 49.5))
#: The settling holds of the FCR-N phase (Hz), in order: below and above nominal, at the
#: FCR-N band's edges.
HOLDS = (49.9, 50.1)
#: FCR-N's dead-band probe (Hz): 10 mHz below nominal, held until settled.
DEAD_BAND_PROBE_HZ = 49.99
#: The largest FCR-N dead band accepted (Hz): half the probe. The bench's own rule (the
#: requirements ask FCR-N to respond in proportion from 50.0 Hz; the model has none).
DEAD_BAND_MAX_HZ = 0.005
#: Per FCR-D direction: (threshold Hz, probe inside it Hz, activation hold Hz, sign of the
#: response), and the operating point's test.
FCR_D = {'fcr-d-up': (49.9, 49.92, 49.7, 1.0), 'fcr-d-down': (50.1, 50.08, 50.3, -1.0)}
PHASE_TESTS = {'fcr-n': 'fcr-n-step', 'fcr-d-up': 'fcr-d-up-ramp',
               'fcr-d-down': 'fcr-d-down-ramp'}
PRODUCTS = tuple(PHASE_TESTS)
#: Inside the FCR-D threshold: how long, and the most the setpoint may move (pu).
THRESHOLD_HOLD_S = 5.0
THRESHOLD_PU = 0.001
#: At the start of a phase, the setpoint within this of the operating point's (pu): the
#: start rule of a run (EvaluationSettings.start_setpoint_tolerance_pu).
START_TOLERANCE_PU = 0.01
HOLD_MIN_S = 11.0
SETTLE_WINDOW_S = 10.0
SETTLE_GAP_S = 5.0
SETTLE_FRACTION = 0.002
SETTLE_ABS_PU = 1e-4
RESTORE_MIN_S = 5.0
RESTORE_FRACTION = 2e-4
RESTORE_ABS_PU = 1e-5
#: Relative deviation of the measured static droop from ``droop`` that is accepted.
DROOP_TOLERANCE = 0.05
#: How long the check waits for the governor to take an operating point (s).
HAND_OVER_S = 2.0


class GovernorCheck(Node):
    def __init__(self, context, namespace=''):
        super().__init__('governor_check', namespace=namespace, context=context)
        from ..sim.runner import build_lanes, make_request
        from ..sim.stepper import PlantSide
        _gov, plant, (model,) = build_lanes([make_request('fcr-n-sine:10', 0.6, 0.04)])
        self.plant = PlantSide(plant).warm()  # the lockstep's plant side, as simulate() runs it
        self.rated = model.rated_power_mw
        self.freq_pub = self.create_publisher(Float64, FREQUENCY.name, qos(FREQUENCY))
        self.clock_pub = self.create_publisher(Clock, CLOCK_TOPIC.name, qos(CLOCK_TOPIC))
        self.power_pub = self.create_publisher(Float64, POWER.name, qos(POWER))
        self.gv_pub = self.create_publisher(Float64, GV_POSITION.name, qos(GV_POSITION))
        self.op_pub = self.create_publisher(String, OPERATING_POINT.name, qos(OPERATING_POINT))
        self.create_subscription(Float64, GV_SETPOINT.name, self._on_setpoint, qos(GV_SETPOINT))
        self.modes = {'up': [], 'down': []}
        self.create_subscription(Bool, PERF_UP.name, lambda m: self.modes['up'].append(m.data),
                                 qos(PERF_UP))
        self.create_subscription(Bool, PERF_DOWN.name,
                                 lambda m: self.modes['down'].append(m.data), qos(PERF_DOWN))
        self.echoes = []
        self.create_subscription(Clock, GOVERNOR_TICK.name,
                                 lambda m: self.echoes.append(clock_tick(m)), qos(GOVERNOR_TICK))
        self.answers = []
        # The stepped mode's rule, as launch applies it (core/contract.py).
        self.contract = OneForOne(topic=absolute(GV_SETPOINT.name, self.get_namespace()))
        self.pausing = False
        self.broken = None

    def _on_setpoint(self, msg):
        self.answers.append(msg.data)
        if self.broken is None:
            try:
                self.contract.setpoint(msg.data, self.pausing)
            except ContractBroken as exc:
                self.broken = exc


class _NoAnswer(Exception):
    pass


class _Lockstep:
    """Plays injector and plant: one frequency message, one answer, one plant step."""

    def __init__(self, node, executor, answer_timeout_s):
        self.node, self.executor, self.answer_timeout_s = node, executor, answer_timeout_s
        self.f, self.u, self.p = [], [], []
        self.applied = 0.5  # the setpoint the plant follows: the last finite one, in [0, 1]
        self.phase_start = 0  # the message that is tick 0 of the current phase
        self.expected_echo = []  # per message, its tick in its phase

    def spin_for(self, seconds):
        until = time.monotonic() + seconds
        while time.monotonic() < until:
            self.executor.spin_once(timeout_sec=0.01)

    def tick(self, fk):
        node, k = self.node, len(self.u)
        pause = node.contract.pause_before(k)
        if pause:
            node.pausing = True
            self.spin_for(pause)
            node.pausing = False
        if node.broken is not None:
            raise node.broken
        node.contract.frequency()
        self.expected_echo.append(k - self.phase_start)
        node.clock_pub.publish(tick_clock(k - self.phase_start))
        node.freq_pub.publish(Float64(data=float(fk)))
        wait_until = time.monotonic() + (self.answer_timeout_s * (3 if k == 0 else 1))
        while len(node.answers) <= k and time.monotonic() < wait_until:
            self.executor.spin_once(timeout_sec=0.01)
        if len(node.answers) <= k:
            raise _NoAnswer(k)
        u = node.answers[k]
        if math.isfinite(u):
            self.applied = min(max(u, 0.0), 1.0)  # NaN or inf: the plant holds the last one
        out = node.plant.tick(np.array([self.applied]))
        power = float(out['power_mw'][0])
        node.gv_pub.publish(Float64(data=float(out['gv_position'][0])))
        node.power_pub.publish(Float64(data=power))
        self.f.append(float(fk))
        self.u.append(u)
        self.p.append(power)
        return u

    def level(self, seconds=1.0, of=None, end=None):
        """Mean of the setpoints (or ``of``) over the last ``seconds`` before ``end``."""
        values = self.u if of is None else of
        end = len(values) if end is None else end
        n = int(round(seconds / DT))
        window = np.asarray(values[max(0, end - n):end], dtype=float)
        return float(window.mean()) if len(window) else math.nan

    def play(self, duration_s, start_hz, end_hz):
        for fk in np.linspace(start_hz, end_hz, int(round(duration_s / DT))):
            self.tick(fk)

    def hold(self, frequency_hz, min_s, max_s, done):
        """Hold ``frequency_hz`` at least ``min_s``, until ``done()`` (checked every second)
        or ``max_s``; returns ``(seconds held, done)``."""
        per_second = int(round(1.0 / DT))
        start = len(self.u)
        while True:
            for _ in range(per_second):
                self.tick(frequency_hz)
            held = (len(self.u) - start) * DT
            if held >= min_s - 1e-9 and done():
                return held, True
            if held >= max_s - 1e-9:
                return held, False

    def settle(self, frequency_hz, reference, max_s):
        """
        Hold ``frequency_hz`` until settled (the module docstring); returns ``(seconds held,
        settled, setpoint level, power level)``, the levels the extrapolated ones when the
        extrapolation settled first.
        """
        start = len(self.u)
        found = {}

        def done():
            if _settled(self, reference):
                found.update(u=self.level(), p=self.level(of=self.p))
                return True
            gap = int(round(SETTLE_GAP_S / DT))
            now = _limit(self.u, start, len(self.u))
            before = _limit(self.u, start, len(self.u) - gap)
            if math.isfinite(now) and math.isfinite(before) and abs(now - before) <= max(
                    SETTLE_FRACTION * abs(now - reference), SETTLE_ABS_PU):
                power = _limit(self.p, start, len(self.p))
                found.update(u=now, p=power if math.isfinite(power) else self.level(of=self.p))
                return True
            return False
        held, ok = self.hold(frequency_hz, HOLD_MIN_S, max_s, done)
        if not ok:
            return held, False, self.level(), self.level(of=self.p)
        return held, True, found['u'], found['p']


def _settled(run, reference):
    """The setpoint's 1 s mean has moved little over the last ``SETTLE_WINDOW_S``."""
    now = run.level()
    before = run.level(end=len(run.u) - int(round(SETTLE_WINDOW_S / DT)))
    if not (math.isfinite(now) and math.isfinite(before)):
        return False
    return abs(now - before) <= max(SETTLE_FRACTION * abs(now - reference), SETTLE_ABS_PU)


def _limit(values, start, end):
    """
    The level ``values[start:end]`` tends to if it approaches it as a first-order system:
    Aitken's extrapolation of the 1 s means ending at ``end - 2 gap``, ``end - gap`` and
    ``end`` (gap ``SETTLE_GAP_S``); NaN without three such means inside the hold or when they
    do not converge geometrically (a ratio of successive changes outside 0 to 0.9).
    """
    gap, width = int(round(SETTLE_GAP_S / DT)), int(round(1.0 / DT))
    if end - 2 * gap - width < start:
        return math.nan
    m0, m1, m2 = (float(np.mean(values[e - width:e])) for e in (end - 2 * gap, end - gap, end))
    d1, d2 = m1 - m0, m2 - m1
    if abs(d2) <= 1e-12:
        return m2
    ratio = d2 / d1 if d1 else math.inf
    if not 0.0 < ratio < 0.9:
        return math.nan
    return m2 + d2 * ratio / (1.0 - ratio)


def phase_operating_point(product, load, droop, fcr_d_droop):
    """The ``run/operating_point`` the check hands for ``product``'s phase: that of the
    study's FCR-N step test, or of the FCR-D ramp test of that direction (FCR-N off), at
    ``load`` with ``droop`` / ``fcr_d_droop``."""
    from ..sim import make_request
    from .common import operating_point
    request = make_request(PHASE_TESTS[product], load,
                           droop if product == 'fcr-n' else fcr_d_droop)
    return operating_point(request, mode='stepped',
                           run_id=f'check-governor-{product}-{uuid.uuid4().hex[:8]}')


def check_governor(namespace='', domain_id=None, timeout_s=10.0, answer_timeout_s=1.0,
                   droop=None, hold_max_s=300.0, restore_max_s=600.0,
                   droop_tolerance=DROOP_TOLERANCE, load=0.6, products=('fcr-n',),
                   fcr_d_droop=None, max_dead_band_hz=DEAD_BAND_MAX_HZ):
    """
    Run the conformance test; returns ``(problems, stats)``.

    ``products``: the phases, in order (``PRODUCTS``). ``load`` (pu) is the operating
    point's initial GV opening; ``droop`` (FCR-N) and ``fcr_d_droop`` (pu) are handed with
    it (0.04 and 0.08 when not given) and, when given, the static droop measured (guide-vane
    and power basis) must match it on one basis within ``droop_tolerance`` (relative).
    ``stats['restored']`` tells whether the governor was brought back to its starting steady
    state.
    """
    _check_options(droop, fcr_d_droop, load, products, hold_max_s, restore_max_s,
                   max_dead_band_hz)
    localhost_only()
    from .common import make_executor
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id,
               signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = GovernorCheck(context, namespace)
    executor = make_executor(context)
    executor.add_node(node)
    try:
        problems = _find_governor(node, executor, timeout_s)
        if problems:
            return problems, {}
        check = _Check(node, executor, answer_timeout_s, hold_max_s, restore_max_s,
                       load, droop, fcr_d_droop, droop_tolerance, max_dead_band_hz)
        return check.run(products)
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)


def _check_options(droop, fcr_d_droop, load, products, hold_max_s, restore_max_s,
                   max_dead_band_hz):
    from ..errors import InputError
    for name, value in (('--droop', droop), ('--fcr-d-droop', fcr_d_droop)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise InputError(f'{name} {value}: expected the droop in pu, > 0 (0.04 = 4 %)')
    if not (math.isfinite(load) and 0.0 < load < 1.0):
        raise InputError(f'--load {load}: expected the initial GV opening in pu, 0 < Y0 < 1')
    for product in products:
        if product not in PRODUCTS:
            raise InputError(f'--products {",".join(products)}: {product!r}: expected '
                             f'{", ".join(PRODUCTS)}')
    if not products or len(set(products)) != len(products):
        raise InputError(f'--products {",".join(products)}: expected each of '
                         f'{", ".join(PRODUCTS)} at most once, at least one')
    for name, value in (('--hold-max', hold_max_s), ('restore_max_s', restore_max_s)):
        if not (math.isfinite(value) and value >= HOLD_MIN_S):
            raise InputError(f'{name} {value}: expected seconds of sim time, at least '
                             f'{HOLD_MIN_S:g}')
    if not (math.isfinite(max_dead_band_hz) and 0 <= max_dead_band_hz <= 0.01):
        raise InputError(f'--max-dead-band {max_dead_band_hz}: expected Hz, 0 to 0.01 (the '
                         'probe is 10 mHz)')


def _find_governor(node, executor, timeout_s):
    """Wait for a governor (a frequency reader and a setpoint writer) and check its QoS;
    the problems, or [] when there is one to check."""
    ns = node.get_namespace()
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not (
            node.count_subscribers(FREQUENCY.name) >= 1
            and node.count_publishers(GV_SETPOINT.name) >= 1):
        executor.spin_once(timeout_sec=0.1)
    problems = []
    if node.count_subscribers(FREQUENCY.name) < 1:
        problems.append(f'no node subscribes {absolute(FREQUENCY.name, ns)} '
                        f'(waited {timeout_s:g} s)')
    if node.count_publishers(GV_SETPOINT.name) < 1:
        problems.append(f'no node publishes {absolute(GV_SETPOINT.name, ns)} '
                        f'(waited {timeout_s:g} s)')
    if problems:
        return problems
    for _ in range(5):
        executor.spin_once(timeout_sec=0.1)  # let both sides match
    name = ', '.join(sorted({i.node_name for i in node.get_publishers_info_by_topic(
        absolute(GV_SETPOINT.name, ns))})) or 'the governor'
    node.contract.governor = name
    subs = list(endpoints(node.get_subscriptions_info_by_topic(absolute(FREQUENCY.name, ns))))
    return qos_problems(endpoints(node.get_publishers_info_by_topic(
        absolute(GV_SETPOINT.name, ns))), subs, absolute(GV_SETPOINT.name, ns),
        absolute(FREQUENCY.name, ns))


class _Check:
    """The phases of one check against one governor, and their verdicts."""

    def __init__(self, node, executor, answer_timeout_s, hold_max_s, restore_max_s, load,
                 droop, fcr_d_droop, droop_tolerance, max_dead_band_hz):
        self.node, self.executor = node, executor
        self.run_ = _Lockstep(node, executor, answer_timeout_s)
        self.answer_timeout_s = answer_timeout_s
        self.hold_max_s, self.restore_max_s = hold_max_s, restore_max_s
        self.load, self.droop, self.fcr_d_droop = load, droop, fcr_d_droop
        self.tolerance, self.max_dead_band_hz = droop_tolerance, max_dead_band_hz
        self.problems, self.stats = [], {}
        self.phases = []  # (product, first message, operating point)
        self.reads_op = node.count_subscribers(OPERATING_POINT.name) >= 1
        self.ramp = None
        self.levels = {}
        self.start_level = None  # the first phase's 50 Hz level

    # -- the operating point ---------------------------------------------------------------
    def hand(self, product):
        """Publish ``product``'s operating point and wait for it to be taken; the phase's
        ticks count from 0 from here."""
        op = phase_operating_point(product, self.load, self.droop or 0.04,
                                   self.fcr_d_droop or 0.08)
        self.node.op_pub.publish(String(data=json.dumps(op)))
        deadline = time.monotonic() + HAND_OVER_S
        while time.monotonic() < deadline and not self.node.op_pub.wait_for_all_acked(
                Duration(seconds=0)):
            self.executor.spin_once(timeout_sec=0.01)
        self.run_.spin_for(0.05)  # the governor's callback
        self.run_.phase_start = len(self.run_.u)
        self.phases.append((product, len(self.run_.u), op))
        return op

    def start(self, product, op):
        """The phase's start at 50 Hz: 3 s, judged against the operating point when the
        governor reads it; held until settled when it does not (it may still be moving from
        the phase before). Returns the 50 Hz level."""
        run = self.run_
        first = len(run.u)
        run.play(*START)
        if not self.reads_op:
            if len(self.phases) > 1:
                _held, _ok, level, _p = run.settle(50.0, run.level(), self.hold_max_s)
                return level
            return run.level()
        seg = np.asarray(run.u[first:], dtype=float)
        off = np.abs(seg - op['initial_gv'])
        if np.any(off > START_TOLERANCE_PU):
            i = int(np.argmax(off > START_TOLERANCE_PU))
            self.problems.append(
                f'{product}: did not start at the operating point handed on '
                f'{absolute(OPERATING_POINT.name, self.node.get_namespace())}: setpoint '
                f'{seg[i]:.4f} pu at message {first + i} (t = {i * DT:.2f} s of the phase), '
                f'initial_gv {op["initial_gv"]:.4f} pu (at most {START_TOLERANCE_PU:g} pu '
                'off): re-initialise from run/operating_point')
        return run.level()

    # -- the run -----------------------------------------------------------------------------
    def run(self, products):
        run, node = self.run_, self.node
        node.pausing = True
        ops = {}
        ops[products[0]] = self.hand(products[0])  # there before the first message
        run.spin_for(3 * PROBE_S)  # before the first message: a governor on its own clock
        node.pausing = False
        started = time.monotonic()
        restored, restore_s, no_answer, tolerance = False, None, False, RESTORE_ABS_PU
        try:
            for i, product in enumerate(products):
                op = ops[product] if i == 0 else self.hand(product)
                level = self.start(product, op)
                if i == 0:
                    self.start_level = level
                if product == 'fcr-n':
                    self.fcr_n(level)
                else:
                    self.fcr_d(product, level)
            if len(products) > 1:
                self.hand(products[0])  # as it started: a governor that reads it resets
            tolerance, restored, restore_s = self.restore()
        except _NoAnswer as exc:
            no_answer = True
            self.problems.append(f'no answer on {absolute(GV_SETPOINT.name, node.get_namespace())}'
                                 f' to frequency message {exc.args[0]} within '
                                 f'{self.answer_timeout_s:g} s')
        except ContractBroken as exc:
            self.problems.append(f'governor contract: {exc}')
        self.finish(time.monotonic() - started, no_answer, products)
        self.stats['restored'] = restored
        if restore_s is not None:
            self.stats['restore_s'] = restore_s
        restart = ('the check left its state in the governor: restart the governor before a '
                   'test run')
        if restore_s is not None and not restored:
            self.problems.append(
                f'not back in steady state: after {restore_s:g} s at 50.0 Hz the setpoint is '
                f'{run.level():.4f} pu, {self.start_level:.4f} pu at the start (tolerance '
                f'{tolerance:.2g} pu); {restart}')
        elif not restored:
            self.problems.append(restart)
        return self.problems, self.stats

    def restore(self):
        run = self.run_
        start_level = self.start_level
        half_step = self.levels.get('half_step', math.nan)
        tolerance = max(RESTORE_FRACTION * half_step, RESTORE_ABS_PU) \
            if math.isfinite(half_step) else RESTORE_ABS_PU

        def back():
            last = np.asarray(run.u[-int(round(1.0 / DT)):], dtype=float)
            return bool(np.all(np.abs(last - start_level) <= tolerance)) and \
                _settled(run, start_level)
        restore_s, restored = run.hold(50.0, RESTORE_MIN_S, self.restore_max_s, back)
        return tolerance, restored, restore_s

    # -- FCR-N -------------------------------------------------------------------------------
    def fcr_n(self, at_50):
        run, levels = self.run_, {50.0: (at_50, run_level_p(self.run_))}
        held, settled = {}, {}
        reference = at_50
        for f_hold in (DEAD_BAND_PROBE_HZ,) + HOLDS:
            held[f_hold], settled[f_hold], u, p = run.settle(f_hold, reference,
                                                             self.hold_max_s)
            levels[f_hold] = (u, p)
            reference = u
        ramp_start = len(run.u)
        run.play(*FCR_D_PART[0])
        self.ramp = (ramp_start, len(run.u))
        for part in FCR_D_PART[1:]:
            run.play(*part)
        self.levels['half_step'] = abs(levels[HOLDS[0]][0] - levels[HOLDS[1]][0]) / 2
        self.levels['fcr-n'] = levels
        self.judge_fcr_n(levels, held, settled)

    def judge_fcr_n(self, levels, held, settled):
        """Sign, static droop and dead band from the settled levels."""
        problems, stats = self.problems, self.stats
        at_50, at_4999, at_499, at_501 = (levels[f][0] for f in (50.0, DEAD_BAND_PROBE_HZ)
                                          + HOLDS)
        stats.update(setpoint_at_50_hz=at_50, setpoint_at_49_9_hz=at_499,
                     setpoint_at_50_1_hz=at_501, setpoint_at_49_99_hz=at_4999,
                     hold_49_9_hz_s=held[49.9], hold_50_1_hz_s=held[50.1])
        for f_hold, ok in settled.items():
            if not ok:
                problems.append(f'not settled: the setpoint still moves after {held[f_hold]:g}'
                                f' s at {f_hold:g} Hz (at most {self.hold_max_s:g} s held); '
                                'it is judged on where it got to')
        if not (math.isfinite(at_50) and math.isfinite(at_499) and math.isfinite(at_501)):
            return
        if not at_499 > at_50 > at_501:
            problems.append('wrong sign: the setpoint must rise when frequency falls (settled '
                            f'levels 50.0 Hz: {at_50:.4f}, 49.9 Hz: {at_499:.4f}, 50.1 Hz: '
                            f'{at_501:.4f} pu)')
            return
        # Static droop: relative frequency change over relative response, between the holds.
        df = (HOLDS[1] - HOLDS[0]) / F_NOMINAL
        dp = (levels[49.9][1] - levels[50.1][1]) / self.node.rated
        self._droop('', df / (at_499 - at_501), df / dp if dp > 0 else math.inf, self.droop)
        # The dead band: where the line through the 10 mHz and the 100 mHz responses (both
        # below 50 Hz) crosses zero; 0 for a response in proportion from 50 Hz.
        probe, edge = 50.0 - DEAD_BAND_PROBE_HZ, 50.0 - HOLDS[0]
        slope = (at_499 - at_4999) / (edge - probe)
        expected = slope * probe
        share = (at_4999 - at_50) / expected if slope > 0 else 0.0
        dead_band = probe * min(1.0, max(0.0, 1.0 - share))
        stats['fcr_n_dead_band_hz'] = dead_band
        if dead_band > self.max_dead_band_hz + 1e-12:
            problems.append(
                f'FCR-N dead band about {dead_band * 1000:.1f} mHz: at {DEAD_BAND_PROBE_HZ:g} '
                f'Hz the setpoint moved {at_4999 - at_50:+.5f} pu, {share:.0%} of the '
                f'{expected:+.5f} pu of a response in proportion (at most '
                f'{self.max_dead_band_hz * 1000:g} mHz: FCR-N is to respond in proportion from '
                '50.0 Hz)')

    def _droop(self, prefix, droop_gv, droop_power, configured):
        stats = self.stats
        stats[f'{prefix}static_droop_gv'] = droop_gv
        stats[f'{prefix}static_droop_power'] = droop_power
        if configured is None:
            return
        stats[f'{prefix}configured_droop'] = float(configured)
        errors = {'guide-vane': abs(droop_gv / configured - 1),
                  'power': abs(droop_power / configured - 1)}
        basis = min(errors, key=errors.get)
        stats[f'{prefix}droop_deviation'] = errors[basis]
        stats[f'{prefix}droop_basis'] = basis
        if errors[basis] > self.tolerance:
            what = f'{prefix[:-1].replace("_", "-").upper()} ' if prefix else ''
            self.problems.append(
                f'{what}static droop {droop_gv:.4g} (guide-vane basis) and {droop_power:.4g} '
                f'(power basis): neither within {self.tolerance:.0%} of the configured '
                f'{configured:g}')

    # -- FCR-D -------------------------------------------------------------------------------
    def fcr_d(self, product, at_50):
        run, stats = self.run_, self.stats
        threshold, probe, active, sign = FCR_D[product]
        prefix = product.replace('-', '_') + '_'
        p_50 = run_level_p(run)
        first = len(run.u)
        run.play(THRESHOLD_HOLD_S, probe, probe)
        moved = float(np.max(np.abs(np.asarray(run.u[first:], dtype=float) - at_50)))
        stats[f'{prefix}setpoint_at_50_hz'] = at_50
        stats[f'{prefix}threshold_move_pu'] = moved
        if not moved <= THRESHOLD_PU:
            self.problems.append(
                f'{product}: responded inside its threshold: the setpoint moved {moved:.4f} pu '
                f'in {THRESHOLD_HOLD_S:g} s at {probe:g} Hz (at most {THRESHOLD_PU:g} pu: '
                f'FCR-D {product[6:]} acts beyond {threshold:g} Hz, and FCR-N is off in this '
                "phase's run/operating_point)")
        held, settled, u, p = run.settle(active, at_50, self.hold_max_s)
        stats[f'{prefix}setpoint_at_{str(active).replace(".", "_")}_hz'] = u
        stats[f'{prefix}hold_s'] = held
        if not settled:
            self.problems.append(f'not settled: the setpoint still moves after {held:g} s at '
                                 f'{active:g} Hz (at most {self.hold_max_s:g} s held); it is '
                                 'judged on where it got to')
        response = sign * (u - at_50)
        if not response > THRESHOLD_PU:
            self.problems.append(
                f'{product}: {"wrong sign" if response < -THRESHOLD_PU else "no response"}: '
                f'the setpoint went from {at_50:.4f} to {u:.4f} pu at {active:g} Hz (expected '
                f'{"a rise" if sign > 0 else "a fall"} beyond {threshold:g} Hz)')
            return
        df = abs(active - threshold) / F_NOMINAL
        dp = sign * (p - p_50) / self.node.rated
        self._droop(prefix, df / response, df / dp if dp > 0 else math.inf, self.fcr_d_droop)

    # -- the whole ---------------------------------------------------------------------------
    def finish(self, elapsed, no_answer, products):
        node, run, problems, stats = self.node, self.run_, self.problems, self.stats
        for _ in range(20):
            self.executor.spin_once(timeout_sec=0.01)  # late extra answers
        if node.broken is not None and not any('governor contract' in p for p in problems):
            problems.append(f'governor contract: {node.broken}')
        sent = len(run.u) + (1 if no_answer else 0)
        stats.update(products=','.join(products), frequency_messages=sent,
                     setpoints=len(node.answers),
                     answers_per_second=len(run.u) / elapsed if elapsed > 0 else None,
                     sim_time_s=len(run.u) * DT, operating_point=self.describe_op())
        if len(node.answers) > sent:
            problems.append(f'wrong rate: {len(node.answers)} setpoints for {sent} frequency '
                            'messages (expected exactly one per message)')
        values = np.asarray(run.u, dtype=float)
        bad = ~np.isfinite(values)
        if bad.any():
            problems.append(f'{int(bad.sum())} setpoints are NaN or inf (first at message '
                            f'{int(np.argmax(bad))})')
        outside = np.isfinite(values) & ((values < 0) | (values > 1))
        if outside.any():
            problems.append(f'{int(outside.sum())} setpoints outside [0, 1] pu (e.g. '
                            f'{values[outside][0]:g} at message {int(np.argmax(outside))})')
        stats['saturated'] = saturation(run.f, values, self.ramp, self.start_level)
        self.judge_modes(len(run.u))
        self.judge_echo()

    def describe_op(self):
        read = 'read by the governor' if self.reads_op else \
            'not read by the governor: it ran on its own settings'
        return (f'Y0 {self.load:g} pu, droop FCR-N {self.droop or 0.04:g}, FCR-D '
                f'{self.fcr_d_droop or 0.08:g} ({read})')

    def judge_modes(self, sent):
        """The performance-mode topics, where published: one per message, never on in a
        phase whose operating point has FCR-D off."""
        for direction, topic in (('up', PERF_UP), ('down', PERF_DOWN)):
            values = self.node.modes[direction]
            key = f'performance_mode_{direction}'
            if not values:
                self.stats[key] = 'not published'
                continue
            name = absolute(topic.name, self.node.get_namespace())
            if len(values) != sent:
                self.problems.append(f'{name}: {len(values)} messages for {sent} frequency '
                                     'messages (expected one per message)')
            on = np.asarray(values[:sent], dtype=bool)
            self.stats[key] = f'{on.sum() * DT:.2f} s on'
            ends = [start for _p, start, _op in self.phases[1:]] + [len(on)]
            for (product, start, op), end in zip(self.phases, ends):
                if not op['fcr_d'] and on[start:end].any():
                    k = start + int(np.argmax(on[start:end]))
                    self.problems.append(f'{name} on at message {k} in the {product} phase, '
                                         'whose run/operating_point has FCR-D off')
                    break

    def judge_echo(self):
        """The tick echo, where published: per setpoint, the tick of the message it answers
        (counted from 0 at each operating point handed, as in a run)."""
        echoes, answers = self.node.echoes, self.node.answers
        if not echoes:
            self.stats['tick_echo'] = 'not published'
            return
        name = absolute(GOVERNOR_TICK.name, self.node.get_namespace())
        if len(echoes) != len(answers):
            self.problems.append(f'{name}: {len(echoes)} echoes for {len(answers)} setpoints '
                                 '(expected one before each setpoint)')
        n = min(len(echoes), len(self.run_.expected_echo))
        got = np.asarray(echoes[:n])
        expected = np.asarray(self.run_.expected_echo[:n])
        wrong = got != expected
        if wrong.any():
            self.stats['tick_echo'] = 'not the message\'s tick'
            i = int(np.argmax(wrong))
            self.problems.append(f'{name}: echo {int(got[i])} for frequency message {i}, '
                                 f'which is tick {int(expected[i])} of its run (ticks count '
                                 'from 0 at each run/operating_point; docs/governor.md)')
        else:
            self.stats['tick_echo'] = 'each setpoint\'s own tick'


def run_level_p(run):
    return run.level(of=run.p)


#: A setpoint this close to 0 or 1 pu is at the guide vanes' limit.
BOUND_PU = 1e-9
#: Setpoints that stay within ``FLAT_PU`` for ``FLAT_S`` while the frequency ramps have
#: stopped at a limit: a linear governor, however slow, keeps moving on a ramp.
FLAT_S, FLAT_PU = 0.3, 1e-9


def saturation(f, u, ramp=None, start_level=None):
    """
    Where the setpoints ``u`` (one per frequency message ``f``) saturate, as notes (a list,
    empty when they never do): at 0 or 1 pu for 0.1 s or more, and on the ramp
    ``ramp = (first, end)`` (message indices; 49.9 to 49.5 Hz) the first ``FLAT_S`` in which
    the setpoint stays within ``FLAT_PU`` while the frequency keeps changing.
    """
    u = np.asarray(u, dtype=float)
    f = np.asarray(f, dtype=float)[:len(u)]
    notes = []
    for bound, word in ((1.0, 'fully open'), (0.0, 'closed')):
        at = np.isfinite(u) & (np.abs(u - bound) <= BOUND_PU)
        if at.sum() * DT >= 0.1 - 1e-9:
            first = int(np.argmax(at))
            notes.append(f'at {bound:g} pu (guide vanes {word}) for {at.sum() * DT:.2f} s, '
                         f'first at message {first} ({f[first]:.3f} Hz)')
    window = int(round(FLAT_S / DT))
    if ramp is not None and ramp[1] - ramp[0] > window:
        seg, fseg = u[ramp[0]:ramp[1]], f[ramp[0]:ramp[1]]
        views = np.lib.stride_tricks.sliding_window_view
        flat = (np.ptp(views(seg, window), axis=1) <= FLAT_PU) & \
            (np.ptp(views(fseg, window), axis=1) > 0)
        if flat.any():
            i = int(np.argmax(flat))
            moved = '' if start_level is None or not math.isfinite(start_level) else \
                f', {seg[i] - start_level:+.4f} pu from its 50 Hz level'
            notes.append(f'stopped at {seg[i]:.4f} pu at {fseg[i]:.3f} Hz (message '
                         f'{ramp[0] + i}{moved}) while the frequency fell on to '
                         f'{fseg[-1]:.1f} Hz: a limit in the governor; its response beyond '
                         'that frequency is the limit\'s, not its droop\'s')
    return notes
