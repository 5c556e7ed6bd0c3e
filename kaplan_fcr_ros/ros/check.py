"""
``kaplan-fcr check-governor``: a conformance sequence against whatever governor is on the
graph (built-in or a user's node).

The checker plays injector and plant (the shipped study unit on the lockstep stepper's plant
side, sim/stepper.PlantSide, so governors that use power feedback see realistic values): it
sends frequency in lockstep, one message at a time, and reports what is wrong: no answer,
more or fewer than one setpoint per frequency message, NaN, setpoints outside [0, 1], a
response of the wrong sign, a static droop other than the one configured. A governor whose
setpoint saturates (stops at a limit of its own while the frequency still moves, or sits at
0 or 1 pu) is said so (``saturated``, notes: a limit is no fault, but the droop and the FCR-D
response are then the limit's; see ``saturation``).

The sequence (sim time, 10 ms per message):

1. 50.0 Hz for 3 s: the starting setpoint (mean of the last second);
2. 49.9 Hz, then 3. 50.1 Hz, each held until the setpoint has settled (its 1 s mean moved by
   at most ``SETTLE_FRACTION`` of the step so far, or ``SETTLE_ABS_PU``, over the last
   ``SETTLE_WINDOW_S``), at least ``HOLD_MIN_S`` and at most ``hold_max_s``: long enough for a
   slow integrating governor (a PI with T_feedback 31 s settles in about 3 minutes). The sign
   is judged on the settled levels, and the static droop is measured from them;
4. a ramp to 49.5 Hz in 2 s and 2 s there (the FCR-D range);
5. 50.0 Hz until the setpoint is back at its starting value (within ``RESTORE_FRACTION`` of the
   measured half-step, at least ``RESTORE_ABS_PU``) and steady, at most ``restore_max_s``: the
   governor then leaves the check in the steady state it started from, so a test run right
   after it gives what a freshly started governor gives. The tolerance is tight (1e-5 pu for
   a 4 % droop): a slow governor answering a short sine period moves its setpoint by less
   than the servo's backlash, and there a leftover of 0.005 pu turns the measured phase by
   tens of degrees. When it does not get back, the check says so: restart the governor.
"""

import math
import time

import numpy as np
import rclpy
from rclpy.node import Node
from std_msgs.msg import Float64

from .. import DT, F_NOMINAL
from ..core.contract import PROBE_S, ContractBroken, OneForOne, qos_problems
from ..topics import FREQUENCY, GV_POSITION, GV_SETPOINT, POWER, absolute
from .common import endpoints, localhost_only, qos

#: The fixed parts of the sequence: (duration s, start Hz, end Hz).
START = (3.0, 50.0, 50.0)
FCR_D_PART = ((2.0, 49.9, 49.5), (2.0, 49.5, 49.5))
#: The settling holds (Hz), in order: below and above nominal, at the FCR-N band's edges.
HOLDS = (49.9, 50.1)
HOLD_MIN_S = 11.0
SETTLE_WINDOW_S = 10.0
SETTLE_FRACTION = 0.002
SETTLE_ABS_PU = 1e-4
RESTORE_MIN_S = 5.0
RESTORE_FRACTION = 2e-4
RESTORE_ABS_PU = 1e-5
#: Relative deviation of the measured static droop from ``droop`` that is accepted.
DROOP_TOLERANCE = 0.05


class GovernorCheck(Node):
    def __init__(self, context, namespace=''):
        super().__init__('governor_check', namespace=namespace, context=context)
        from ..sim.runner import build_lanes, make_request
        from ..sim.stepper import PlantSide
        _gov, plant, (model,) = build_lanes([make_request('fcr-n-sine:10', 0.6, 0.04)])
        self.plant = PlantSide(plant).warm()  # the lockstep's plant side, as simulate() runs it
        self.rated = model.rated_power_mw
        self.freq_pub = self.create_publisher(Float64, FREQUENCY.name, qos(FREQUENCY))
        self.power_pub = self.create_publisher(Float64, POWER.name, qos(POWER))
        self.gv_pub = self.create_publisher(Float64, GV_POSITION.name, qos(GV_POSITION))
        self.create_subscription(Float64, GV_SETPOINT.name, self._on_setpoint, qos(GV_SETPOINT))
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


def _settled(run, reference):
    """The setpoint's 1 s mean has moved little over the last ``SETTLE_WINDOW_S``."""
    now = run.level()
    before = run.level(end=len(run.u) - int(round(SETTLE_WINDOW_S / DT)))
    if not (math.isfinite(now) and math.isfinite(before)):
        return False
    return abs(now - before) <= max(SETTLE_FRACTION * abs(now - reference), SETTLE_ABS_PU)


def check_governor(namespace='', domain_id=None, timeout_s=10.0, answer_timeout_s=1.0,
                   droop=None, hold_max_s=300.0, restore_max_s=600.0,
                   droop_tolerance=DROOP_TOLERANCE):
    """
    Run the conformance sequence; returns ``(problems, stats)``.

    ``droop`` (pu, optional): the droop the governor is configured with; the static droop
    measured (guide-vane and power basis) must match it on one basis within
    ``droop_tolerance`` (relative). ``stats['restored']`` tells whether the governor was
    brought back to its starting steady state.
    """
    from ..errors import InputError
    if droop is not None and not (math.isfinite(droop) and droop > 0):
        raise InputError(f'--droop {droop}: expected the configured droop in pu, > 0 '
                         '(0.04 = 4 %)')
    for name, value in (('--hold-max', hold_max_s), ('restore_max_s', restore_max_s)):
        if not (math.isfinite(value) and value >= HOLD_MIN_S):
            raise InputError(f'{name} {value}: expected seconds of sim time, at least '
                             f'{HOLD_MIN_S:g}')
    localhost_only()
    from .common import make_executor
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id,
               signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = GovernorCheck(context, namespace)
    executor = make_executor(context)
    executor.add_node(node)
    ns = node.get_namespace()
    problems = []
    stats = {}
    restart = ('the check left its state in the governor: restart the governor before a '
               'test run')
    try:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not (
                node.count_subscribers(FREQUENCY.name) >= 1
                and node.count_publishers(GV_SETPOINT.name) >= 1):
            executor.spin_once(timeout_sec=0.1)
        if node.count_subscribers(FREQUENCY.name) < 1:
            problems.append(f'no node subscribes {absolute(FREQUENCY.name, ns)} '
                            f'(waited {timeout_s:g} s)')
        if node.count_publishers(GV_SETPOINT.name) < 1:
            problems.append(f'no node publishes {absolute(GV_SETPOINT.name, ns)} '
                            f'(waited {timeout_s:g} s)')
        if problems:
            return problems, stats
        for _ in range(5):
            executor.spin_once(timeout_sec=0.1)  # let both sides match
        name = ', '.join(sorted({i.node_name for i in node.get_publishers_info_by_topic(
            absolute(GV_SETPOINT.name, ns))})) or 'the governor'
        node.contract.governor = name
        subs = [e for e in endpoints(node.get_subscriptions_info_by_topic(
            absolute(FREQUENCY.name, ns)))]
        problems += qos_problems(endpoints(node.get_publishers_info_by_topic(
            absolute(GV_SETPOINT.name, ns))), subs, absolute(GV_SETPOINT.name, ns),
            absolute(FREQUENCY.name, ns))
        if problems:
            return problems, stats
        run = _Lockstep(node, executor, answer_timeout_s)
        node.pausing = True
        run.spin_for(3 * PROBE_S)  # before the first message: a governor on its own clock
        node.pausing = False
        started = time.monotonic()
        levels, held, settled, powers = {}, {}, {}, {}
        ramp = None
        restored, restore_s, no_answer = False, None, False
        try:
            run.play(*START)
            levels[50.0], powers[50.0] = run.level(), run.level(of=run.p)
            reference = levels[50.0]
            for f_hold in HOLDS:
                held[f_hold], settled[f_hold] = run.hold(
                    f_hold, HOLD_MIN_S, hold_max_s, lambda ref=reference: _settled(run, ref))
                levels[f_hold], powers[f_hold] = run.level(), run.level(of=run.p)
                reference = levels[f_hold]
            ramp_start = len(run.u)
            run.play(*FCR_D_PART[0])
            ramp = (ramp_start, len(run.u))
            for part in FCR_D_PART[1:]:
                run.play(*part)
            start_level = levels[50.0]
            half_step = abs(levels[HOLDS[0]] - levels[HOLDS[1]]) / 2
            tolerance = max(RESTORE_FRACTION * half_step, RESTORE_ABS_PU) \
                if math.isfinite(half_step) else RESTORE_ABS_PU

            def back():
                last = np.asarray(run.u[-int(round(1.0 / DT)):], dtype=float)
                return bool(np.all(np.abs(last - start_level) <= tolerance)) and \
                    _settled(run, start_level)
            restore_s, restored = run.hold(50.0, RESTORE_MIN_S, restore_max_s, back)
        except _NoAnswer as exc:
            no_answer = True
            problems.append(f'no answer on {absolute(GV_SETPOINT.name, ns)} to frequency '
                            f'message {exc.args[0]} within {answer_timeout_s:g} s')
        except ContractBroken as exc:
            problems.append(f'governor contract: {exc}')
        elapsed = time.monotonic() - started
        for _ in range(20):
            executor.spin_once(timeout_sec=0.01)  # late extra answers
        if node.broken is not None and not any('governor contract' in p for p in problems):
            problems.append(f'governor contract: {node.broken}')
        sent = len(run.u) + (1 if no_answer else 0)
        stats = {'frequency_messages': sent, 'setpoints': len(node.answers),
                 'answers_per_second': len(run.u) / elapsed if elapsed > 0 else None}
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
        stats['saturated'] = saturation(run.f, values, ramp, levels.get(50.0))
        if len(levels) == 1 + len(HOLDS) and not bad.any():
            _judge(problems, stats, levels, powers, held, settled, node.rated, droop,
                   droop_tolerance, hold_max_s)
        stats['restored'] = restored
        if restore_s is not None:
            stats['restore_s'] = restore_s
        if restore_s is not None and not restored:
            problems.append(
                f'not back in steady state: after {restore_s:g} s at 50.0 Hz the setpoint is '
                f'{run.level():.4f} pu, {start_level:.4f} pu at the start (tolerance '
                f'{tolerance:.2g} pu); {restart}')
        elif not restored:
            problems.append(restart)
        return problems, stats
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)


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


def _judge(problems, stats, levels, powers, held, settled, rated_mw, droop, tolerance,
           hold_max_s):
    """Sign and static droop from the settled levels."""
    at_50, at_499, at_501 = levels[50.0], levels[49.9], levels[50.1]
    stats.update(setpoint_at_50_hz=at_50, setpoint_at_49_9_hz=at_499,
                 setpoint_at_50_1_hz=at_501, hold_49_9_hz_s=held[49.9],
                 hold_50_1_hz_s=held[50.1])
    for f_hold in HOLDS:
        if not settled[f_hold]:
            problems.append(f'not settled: the setpoint still moves after {held[f_hold]:g} s '
                            f'at {f_hold:g} Hz (at most {hold_max_s:g} s held); the sign and '
                            'droop are judged on where it got to')
    if not at_499 > at_50 > at_501:
        problems.append('wrong sign: the setpoint must rise when frequency falls (settled '
                        f'levels 50.0 Hz: {at_50:.4f}, 49.9 Hz: {at_499:.4f}, 50.1 Hz: '
                        f'{at_501:.4f} pu)')
        return
    # Static droop: relative frequency change over relative response, between the holds.
    df = (HOLDS[1] - HOLDS[0]) / F_NOMINAL
    droop_gv = df / (at_499 - at_501)
    dp = (powers[49.9] - powers[50.1]) / rated_mw
    droop_power = df / dp if dp > 0 else math.inf
    stats.update(static_droop_gv=droop_gv, static_droop_power=droop_power)
    if droop is not None:
        stats['configured_droop'] = float(droop)
        errors = {'guide-vane': abs(droop_gv / droop - 1),
                  'power': abs(droop_power / droop - 1)}
        basis = min(errors, key=errors.get)
        stats['droop_deviation'] = errors[basis]
        stats['droop_basis'] = basis
        if errors[basis] > tolerance:
            problems.append(f'static droop {droop_gv:.4g} (guide-vane basis) and '
                            f'{droop_power:.4g} (power basis): neither within '
                            f'{tolerance:.0%} of the configured {droop:g}')
