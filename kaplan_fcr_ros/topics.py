"""
Topic names, message types and QoS of the node graph: the one source of truth.

Pure data, no rclpy: the bag writer, the in-process runner and the ROS adapters all read it
(docs/architecture.md, "The node graph"). Topic names are relative, so a namespace isolates a run.
"""

import bisect
from dataclasses import dataclass

FLOAT64 = 'std_msgs/msg/Float64'
BOOL = 'std_msgs/msg/Bool'
STRING = 'std_msgs/msg/String'
CLOCK = 'rosgraph_msgs/msg/Clock'


@dataclass(frozen=True)
class Topic:
    """
    A topic of the graph: relative name, message type, unit and durability; a per-tick signal
    topic also has its ``key``, the name of its signal in ``RunResult.signals``, the results
    and :func:`~kaplan_fcr_ros.evaluation.recordings.load_bag` (``POWER.key == 'power_mw'``).
    """

    name: str
    msgtype: str
    unit: str
    description: str
    latched: bool = False  # transient-local durability (late joiners and the bag get it)
    key: str = None  # the signal's name in results and RunResult.signals; None: not a signal


CLOCK_TOPIC = Topic('clock', CLOCK, 's', 'sim time, owned by the injector (/clock in the root '
                    'namespace)')
FREQUENCY = Topic('fcr/frequency', FLOAT64, 'Hz', 'measured grid frequency (the FME output)',
                  key='frequency')
GV_SETPOINT = Topic('governor/gv_setpoint', FLOAT64, 'pu', 'guide-vane opening setpoint',
                    key='gv_setpoint')
PERF_UP = Topic('governor/performance_mode_up', BOOL, '', 'FCR-D up performance mode on',
                key='performance_up')
PERF_DOWN = Topic('governor/performance_mode_down', BOOL, '', 'FCR-D down performance mode on',
                  key='performance_down')
GV_POSITION = Topic('plant/gv_position', FLOAT64, 'pu', 'measured guide-vane opening',
                    key='gv_position')
RUNNER_ANGLE = Topic('plant/runner_angle', FLOAT64, 'pu', 'measured runner-blade angle',
                     key='runner_angle')
POWER = Topic('plant/power', FLOAT64, 'MW', 'active power', key='power_mw')
FLOW = Topic('plant/flow', FLOAT64, 'pu', 'water flow', key='flow')
HEAD = Topic('plant/head', FLOAT64, 'pu', 'head at the turbine', key='head')
RUN_METADATA = Topic('run/metadata', STRING, 'JSON', 'unit, test, edition, mode, version',
                     latched=True)
RESULTS = Topic('evaluator/results', STRING, 'JSON', 'requirement results', latched=True)
RUN_STATUS = Topic('run/status', STRING, 'JSON', "the injector's running / done / failed notice",
                   latched=True)
OPERATING_POINT = Topic('run/operating_point', STRING, 'JSON',
                        'what a governor needs to configure itself: test, product, initial GV, '
                        'droops per product, edition, mode shifting', latched=True)
TICK_TIMES = Topic('fcr/tick_times', STRING, 'JSON', 'real time: when each frequency tick left '
                   'the injector (monotonic clock), written at the end of the run',
                   latched=True)
PLANT_TIMING = Topic('plant/timing', STRING, 'JSON', 'real time: per plant tick its lateness '
                     'and the setpoint it used, per setpoint its arrival (monotonic clock), '
                     'written at the end of the run', latched=True)
GOVERNOR_TICK = Topic('governor/tick', CLOCK, 's', 'optional echo: the clock value of the '
                      'frequency tick the governor answers, published before each setpoint')
RUN_CLAIM = Topic('run/claim', STRING, 'JSON', "the launcher's claim on the namespace: run id, "
                  'pid, host, bag', latched=True)

#: The per-tick signal topics, in the order one tick publishes them.
SIGNAL_TOPICS = (FREQUENCY, GV_SETPOINT, PERF_UP, PERF_DOWN, GV_POSITION, RUNNER_ANGLE,
                 POWER, FLOW, HEAD)
#: The signal names of the per-tick topics, in topic order (``RunResult.signals`` keys).
SIGNAL_KEYS = tuple(t.key for t in SIGNAL_TOPICS)
#: The per-tick topic of each signal name.
TOPIC_OF_SIGNAL = {t.key: t for t in SIGNAL_TOPICS}
#: Every topic a run records.
ALL_TOPICS = (CLOCK_TOPIC,) + SIGNAL_TOPICS + (RUN_METADATA, RESULTS, RUN_STATUS, TICK_TIMES,
                                               PLANT_TIMING)
#: Topics of the run that are not recorded (the operating point is in ``run/metadata`` too;
#: the governor's tick echo is in ``plant/timing``).
CONTROL_TOPICS = (OPERATING_POINT, RUN_CLAIM, GOVERNOR_TICK)

#: Signals the scorers read (evaluation/), by the topic that carries them.
SCORED_TOPICS = {t.key: t.name for t in (FREQUENCY, POWER, PERF_UP, PERF_DOWN, GV_POSITION,
                                          FLOW)}

#: Signal names of the plant's outputs (its topics under ``plant/``).
PLANT_SIGNAL_KEYS = frozenset(t.key for t in SIGNAL_TOPICS if t.name.startswith('plant/'))


def plant_ticks(record):
    """The ticks the plant had run when the injector said "done": the length of its timing
    record's ``tick_us`` (``plant/timing``), None without a usable record."""
    ticks = record.get('tick_us') if isinstance(record, dict) else None
    return len(ticks) if isinstance(ticks, list) else None


def plant_ticks_before_run(tick_times, plant):
    """
    Real time: the plant ticks that ran before the run's first frequency left the injector
    (``fcr/tick_times`` and ``plant/timing``, one monotonic clock). The plant ticks from its
    first setpoint, so a governor that publishes before the first frequency (an own-clock one,
    a PLC) has it tick early; those ticks' outputs come first on every ``plant/`` topic and
    are not the run's. 0 without usable records.
    """
    try:
        first = float(tick_times['epoch_s']) + int(tick_times['sent_us'][0]) * 1e-6
        epoch = float(plant['epoch_s'])
        # tick_us rises: the first tick at or after the first frequency, by bisection (the
        # end of a run asks after every message, and a long run has 10^5 ticks and more)
        return bisect.bisect_left(plant['tick_us'], True,
                                  key=lambda us: epoch + int(us) * 1e-6 >= first)
    except (TypeError, KeyError, IndexError, ValueError):
        return 0


def real_time_ticks(tick_times, plant):
    """``(ticks_run, plant_skip)`` of a real-time run's two timing records (either may be
    None): the plant's ticks at "done" (``plant_ticks``) and those before the first frequency
    (``plant_ticks_before_run``), as ``evaluation.recordings.pair_by_count`` takes them."""
    return plant_ticks(plant), plant_ticks_before_run(tick_times, plant)


def real_time_awaited(expected_ticks, tick_times, plant):
    """
    Real time, at the end of a run: how many samples each scored topic must hold before the
    run is scored or its bag closed, ``(others, plant_topics)``: the ticks scored (the
    injector's ``expected_ticks``, or the plant's ticks of the run at "done" if fewer) and, on
    the ``plant/`` topics, as many again as the plant ran before the first frequency
    (``plant_ticks_before_run``). The live evaluator and the recorder both wait for them.
    """
    ran, skip = real_time_ticks(tick_times, plant)
    ticks = expected_ticks if ran is None else min(expected_ticks, ran - skip)
    return ticks, ticks + skip


#: Topics of the PLC bridge (``--governor modbus``, kaplan_fcr_ros/ros/modbus_bridge.py):
#: recorded in the runs that have one (the recorder's ``extra_topics``), absent elsewhere.
PLC_IO_LATENCY = Topic('plc/io_latency', FLOAT64, 's', 'Modbus write+read round trip of each '
                       'tick, measured by the bridge (NaN: the PLC did not answer)')
PLC_IO_TIMING = Topic('plc/io_timing', STRING, 'JSON', "the bridge's round-trip figures at the "
                      'end of the run (count, failed, median, p99, max)', latched=True)
PLC_STATUS = Topic('plc/status', STRING, 'JSON', "the bridge's link: connected, or failed with "
                   'the reason', latched=True)
PLC_TOPICS = (PLC_IO_LATENCY, PLC_IO_TIMING, PLC_STATUS)
#: Topics a run may record beside ALL_TOPICS, by name (the recorder's ``extra_topics``).
EXTRA_TOPICS = {t.name: t for t in PLC_TOPICS}
#: Latency records (evaluation/latency.py) by the latched topic that carries them.
LATENCY_RECORDS = {PLC_IO_TIMING.name: 'plc_io'}

#: Node names of the graph (the governor is replaceable: an external one has its own name).
INJECTOR, GOVERNOR, PLANT, EVALUATOR, RECORDER = (
    'fcr_injector', 'fcr_governor', 'kaplan_plant', 'fcr_evaluator', 'mcap_recorder')
#: The PLC bridge, the governor of a ``--governor modbus`` run.
PLC_BRIDGE = 'plc_bridge'
#: Prefix of the launcher's own node (``fcr_launcher_<pid>``), which publishes ``run/claim``.
LAUNCHER_PREFIX = 'fcr_launcher'
#: The one node that may publish each topic of a run (``GOVERNOR`` stands for whatever node
#: is the governor). Any other publisher is foreign: the run fails, naming it.
PUBLISHER_OF = {CLOCK_TOPIC: INJECTOR, FREQUENCY: INJECTOR, RUN_METADATA: INJECTOR,
                RUN_STATUS: INJECTOR, OPERATING_POINT: INJECTOR, GV_SETPOINT: GOVERNOR,
                PERF_UP: GOVERNOR, PERF_DOWN: GOVERNOR, GV_POSITION: PLANT,
                RUNNER_ANGLE: PLANT, POWER: PLANT, FLOW: PLANT, HEAD: PLANT,
                RESULTS: EVALUATOR, RUN_CLAIM: LAUNCHER_PREFIX, TICK_TIMES: INJECTOR,
                PLANT_TIMING: PLANT, GOVERNOR_TICK: GOVERNOR}

#: The recorder's subscriptions live on this node of its own (ros/recorder.py).
RECORDER_TAP = 'mcap_recorder_tap'
#: The per-tick (volatile) topics each node of the built-in graph reads. A volatile sample
#: reaches only the readers its writer has matched when it is written, so a writer is ready
#: when it has matched every reader named here (``volatile_readers``); the latched topics
#: reach late joiners anyway. The governor's tick echo is read in real time only.
VOLATILE_READS = {
    INJECTOR: (GV_SETPOINT, POWER),
    GOVERNOR: (FREQUENCY, POWER),
    PLANT: (GV_SETPOINT, GOVERNOR_TICK),
    EVALUATOR: tuple(TOPIC_OF_SIGNAL[key] for key in SCORED_TOPICS) + (GV_SETPOINT,),
    RECORDER_TAP: (CLOCK_TOPIC,) + SIGNAL_TOPICS,
}


def volatile_readers(topic, governor='builtin'):
    """The nodes of the graph that read ``topic`` (a per-tick topic): the built-in graph's
    (``VOLATILE_READS``), without the governor's when another governor runs (an external
    node or a PLC bridge reads what it likes: it is not waited for)."""
    return tuple(name for name, topics in VOLATILE_READS.items()
                 if topic in topics and (governor == 'builtin' or name != GOVERNOR))


#: Reliable, keep-last depth for the 100 Hz signals on every node of the graph (publishers and
#: subscriptions): 100 s of samples, so a recorder or evaluator starved of CPU can fall that far
#: behind a publisher without a loss (1000 was seen to lose 9 of 20 000 under load). The
#: history costs memory only while a reader lags (measured: 1.9 MiB for 9 idle topics at either
#: depth; 131 MiB with 10 000 samples queued on each of 9 topics, writer and reader in one
#: process, against 5 MiB at depth 1000). Depth is not part of DDS QoS matching: an external
#: governor with the documented depth 1000 still matches.
SIGNAL_QOS_DEPTH = 10000


def absolute(topic_name, namespace=''):
    """Return the fully qualified name of a relative topic under ``namespace``."""
    if topic_name.startswith('/'):
        return topic_name
    ns = '/' + namespace.strip('/') if namespace.strip('/') else ''
    return f'{ns}/{topic_name}'


def qos_profile(topic):
    """Return the QoS of ``topic`` as plain data (rosbag2 metadata field names)."""
    return {
        'history': 'keep_last',
        'depth': 1 if topic.latched else SIGNAL_QOS_DEPTH,
        'reliability': 'reliable',
        'durability': 'transient_local' if topic.latched else 'volatile',
        'deadline': {'sec': 0, 'nsec': 0},
        'lifespan': {'sec': 0, 'nsec': 0},
        'liveliness': 'automatic',
        'liveliness_lease_duration': {'sec': 0, 'nsec': 0},
        'avoid_ros_namespace_conventions': False,
    }
