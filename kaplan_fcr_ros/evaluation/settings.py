"""
Evaluation choices the TSO documents leave open, as settings with documented defaults.

``steady_state_window_s``: each ``P_ss`` is the mean power over the last 60 s of its hold (as
public evaluators do). ``baseline_window_s``: the pre-event baseline of an activation (ramp 1,
ramp 5) is the mean power over the 10 s before the ramp starts (the steady-state power before
the event, usable for measured data as well). ``t_fme_s``: the FME time constant multiplied
into ``F(jw)`` when the test signal bypasses the frequency measurement (the simulator injects
it directly: default 1 s as the TSOs prescribe; the study used 0). ``nyquist_points``: the
Nyquist curve is interpolated between tested periods on a log-spaced frequency grid,
log-magnitude and unwrapped phase linear in log frequency. ``drop_back_tolerance``: after
7.5 s the activated power may dip below ``dP_7.5s`` by this fraction of ``dP_theo`` (small,
well-damped oscillations). ``retention_settle_s`` / ``retention_min_fraction``: Requirement
12, the activation at the end of the ramp-3 hold (its ``P_ss,3`` window) must be at least
this fraction of the highest 10 s mean reached in the hold from ``retention_settle_s`` after
the ramp (a response that decays fails; one still rising passes). ``reduction_step``: resolution of the reduction-factor search (0.001, for every
requirement with a reduction factor: 1, 1b, 2, 3 and 9). ``fme_in_loop``: the test signal
went through the frequency measurement equipment (a field test injecting at the FME input),
so ``F(jw)`` already contains it and no ``F_FME`` is applied (``t_fme_s`` is then ignored).
``performance_extension_decades``: Requirement 9 ("for all w") is judged between the tested
periods, where ``F`` is measured (as the study evaluates it); with a value > 0 it is also
checked this many decades beyond the shortest and longest tested period, as advice beside
the verdict (``F`` held beyond the shortest, a first-order lag through the longest: see
:mod:`kaplan_fcr_ros.evaluation.sine`). Default 0: no extrapolation.

Real-time quality gate (runs recorded with ``--mode realtime``; their ``run/metadata``
``timing`` holds the injector's tick lateness): the run is not evaluable when more than
``realtime_max_late_share`` of its ticks were late by more than the recorded threshold (5 ms),
or when its worst tick was more than ``realtime_max_lateness_s`` late. Defaults: 5 % of the
ticks, and 0.1 s (1 % of the shortest sine period tested, 10 s: at most 3.6 degrees of phase
on one sample; what the scores are sensitive to is the size of the delays, which the worst
bounds, more than the number of ticks a few ms late). Stepped and in-process runs have no
wall clock to keep and are not gated.

The same gate covers the governor and the plant (their records, ``fcr/tick_times`` and
``plant/timing``, :mod:`kaplan_fcr_ros.evaluation.timing`): the plant's ticks are held to the
same two limits as the injector's, and the setpoint each plant tick used may be at most
``realtime_max_setpoint_age_s`` old (since it arrived; default 0.1 s, as the worst lateness)
and have arrived at most ``realtime_max_setpoint_latency_s`` after its frequency tick left
(default 0.1 s). Ticks without a fresh setpoint and duplicated answers are reported, not
gated: the plant holds the latest setpoint, which is the rule of the real-time mode.

Latency gates (:mod:`kaplan_fcr_ros.evaluation.latency`): a delay measured in the loop, per
named record. ``plc_io``, the PLC bridge's Modbus write+read round trip per tick, is within
limits when its median is at most ``plc_io_max_median_s`` (5 ms: half a tick), its 99th
percentile at most ``plc_io_max_p99_s`` (20 ms: two ticks) and its worst at most
``plc_io_max_s`` (0.1 s, the real-time gate's worst tick lateness), with at most
``plc_io_max_failed`` ticks without an answer (0) and at most ``plc_io_max_skipped_share``
of the run's ticks skipped (1 %: the bridge exchanges for the newest tick only, so a PLC
slower than the tick rate is skipped over; it never works on a queue of old frequencies). A
run over a limit is not evaluable.

The governor's setpoints (:mod:`kaplan_fcr_ros.evaluation.setpoints`, every run that recorded
them): while the frequency holds at the start of the test signal each setpoint lies within
``start_setpoint_tolerance_pu`` (0.01 pu of GV opening; the model governor's own setpoints
move less than 0.002 pu in that window on the study's programme) of the operating point's;
over a step, ramp or sine test the setpoint moves more than ``response_min_setpoint_pu``
(0.001 pu; the model governor's least movement on the study's programme is 0.011 pu, on the
10 s sine); every setpoint lies within 0..1 pu. A run breaking one is not evaluable.
"""

from dataclasses import asdict, dataclass, replace


@dataclass(frozen=True)
class EvaluationSettings:
    steady_state_window_s: float = 60.0
    baseline_window_s: float = 10.0
    t_fme_s: float = 1.0
    nyquist_points: int = 2000
    drop_back_tolerance: float = 0.01
    retention_settle_s: float = 60.0
    retention_min_fraction: float = 0.95
    reduction_step: float = 0.001
    fme_in_loop: bool = False
    performance_extension_decades: float = 0.0
    realtime_max_late_share: float = 0.05
    realtime_max_lateness_s: float = 0.1
    realtime_max_setpoint_age_s: float = 0.1
    realtime_max_setpoint_latency_s: float = 0.1
    plc_io_max_median_s: float = 0.005
    plc_io_max_p99_s: float = 0.02
    plc_io_max_s: float = 0.1
    plc_io_max_failed: int = 0
    plc_io_max_skipped_share: float = 0.01
    start_setpoint_tolerance_pu: float = 0.01
    response_min_setpoint_pu: float = 0.001

    @property
    def applied_t_fme_s(self):
        """The FME time constant multiplied into ``F(jw)``: 0 when the FME is in the loop."""
        return 0.0 if self.fme_in_loop else float(self.t_fme_s)

    def fme_assumption(self):
        """What the sine scoring assumed about the FME, for results and console."""
        if self.fme_in_loop:
            return {'fme_in_loop': True, 't_fme_s': 0.0,
                    'note': 'test signal through the FME: no F_FME correction'}
        if self.t_fme_s:
            return {'fme_in_loop': False, 't_fme_s': float(self.t_fme_s),
                    'note': f'test signal bypassed the FME: F multiplied by '
                            f'1/({self.t_fme_s:g} s + 1)'}
        return {'fme_in_loop': False, 't_fme_s': 0.0,
                'note': 'no F_FME correction (T_FME = 0)'}

    def latency_limits(self, name):
        """The :class:`~kaplan_fcr_ros.evaluation.latency.LatencyLimits` of a latency record
        (``plc_io``): the fields ``<name>_max_median_s``, ``_max_p99_s``, ``_max_s`` and
        ``_max_failed``."""
        from .latency import LatencyLimits
        try:
            return LatencyLimits(getattr(self, f'{name}_max_median_s'),
                                 getattr(self, f'{name}_max_p99_s'),
                                 getattr(self, f'{name}_max_s'),
                                 getattr(self, f'{name}_max_failed'),
                                 getattr(self, f'{name}_max_skipped_share', None))
        except AttributeError:
            raise ValueError(f'latency record {name!r}: no limits in EvaluationSettings') from None

    def with_(self, **changes):
        return replace(self, **{k: v for k, v in changes.items() if v is not None})

    def to_dict(self):
        return asdict(self)
