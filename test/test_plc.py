"""
The PLC parts without ROS: the register-map file, the register codecs, the soft PLC's
PI-droop, the soft PLC over Modbus TCP on loopback, and the generic latency gate.

Expected values: IEEE 754 single precision (1.0 is 0x3F800000, -2.5 is 0xC0200000); the
PI-droop's step response is the closed form of ``y/e = (1/Ep)(K T s + 1)/((K + 1) T s + 1)``
(docs/model.md, "Governor"), exact at the samples for a held input.
"""

import copy
import math
import socket
import threading
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kaplan_fcr_ros.errors import InputError
from kaplan_fcr_ros.evaluation.latency import LatencyLimits, gate, summarize
from kaplan_fcr_ros.evaluation.score import score_run
from kaplan_fcr_ros.evaluation.settings import EvaluationSettings
from kaplan_fcr_ros.plc.codec import CodecError, Float32Codec, IntCodec, float32_round
from kaplan_fcr_ros.plc.link import PlcError, PlcLink
from kaplan_fcr_ros.plc.pi_droop import PiDroop
from kaplan_fcr_ros.plc.regmap import load_map, parse_map
from kaplan_fcr_ros.plc.softplc import SoftPlc, serve
from kaplan_fcr_ros.safe_yaml import load as load_yaml
from kaplan_fcr_ros.unit_config import PACKAGE_ROOT

EXAMPLE = PACKAGE_ROOT / 'config' / 'plc' / 'example_map.yaml'


def example():
    return load_yaml(EXAMPLE)


# -- the register map ----------------------------------------------------------------------
def test_the_example_map_loads_and_costs_two_requests_a_tick():
    regmap = load_map(EXAMPLE)
    assert regmap.unit_id == 1 and regmap.port == 5020
    requests = regmap.tick_requests()
    # frequency (2) + power (2) + gv_position + runner_angle at 0..5: one write of 6
    # registers; gv_setpoint (2) + heartbeat at 100..102: one read of 3.
    assert [(r.function, r.address, r.count) for r in requests] == [(16, 0, 6), (3, 100, 3)]
    assert [e.name for e in requests[0].entries] == ['frequency', 'power', 'gv_position',
                                                     'runner_angle']
    assert sorted(regmap.enable) == ['fcr-d-down', 'fcr-d-up', 'fcr-n']
    assert sorted(regmap.setup) == ['droop_fcr_n', 'load_gv']


def edited(data, path, value):
    """``data`` with the key at ``path`` set to ``value`` (removed for ``KeyError``)."""
    node = data
    for key in path[:-1]:
        node = node[key]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return data


def _with(path, value):
    return edited(example(), path, value)


@pytest.mark.parametrize('path, value, message', [
    (('signals', 'frequency', 'address'), -1,
     'signals.frequency.address: -1: expected an integer 0 to 65535'),
    (('signals', 'frequency', 'function'), 3,
     'signals.frequency.function: 3: expected a write function code: 6 or 16'),
    (('signals', 'gv_setpoint', 'function'), 16,
     'signals.gv_setpoint.function: 16: expected a read function code: 3 or 4'),
    (('signals', 'power', 'type'), 'int64',
     "signals.power.type: 'int64': expected int16 or uint16 or int32 or uint32 or float32 or "
     "bits"),
    (('signals', 'power', 'word_order'), 'middle',
     "signals.power.word_order: 'middle': expected big or little"),
    (('signals', 'gv_position', 'scale'), 0,
     'signals.gv_position.scale: 0: expected a finite number, not 0'),
    (('signals', 'gv_position', 'word_order'), 'big',
     "signals.gv_position.word_order: 'big': expected no word_order with a one-register type"),
    (('signals', 'frequency', 'function'), 6,
     'signals.frequency.function: 6: expected 16 for a float32'),
    (('signals', 'frequency', 'scale'), 0.01,
     'signals.frequency.scale: 0.01: expected no scale with float32'),
    (('signals', 'gv_setpoint'), KeyError,
     'signals.gv_setpoint: None: expected an entry (it is required)'),
    (('signals', 'speed'), {'function': 16, 'address': 40},
     'signals.speed: '),
    (('enable', 'fcr-n', 'type'), 'float32',
     "enable.fcr-n.type: 'float32': expected no type with a coil function (5)"),
    (('unit_id',), 300, 'unit_id: 300: expected an integer 0 to 255'),
    (('schema',), 2, 'schema: 2: expected 1'),
    (('registers',), 4, "registers: 4: expected one of the keys schema, port"),
    (('signals', 'runner_angle', 'address'), 4,
     "runner_angle: address 4 (holding register 4) is also gv_position's"),
    (('signals', 'heartbeat', 'address'), 101,
     "heartbeat: address 101 (holding register 101) is also gv_setpoint's"),
    # issue 27: a float heartbeat could hold NaN, which never counts as stuck
    (('signals', 'heartbeat', 'type'), 'float32',
     "signals.heartbeat.type: 'float32': expected int16, uint16, int32, uint32 (a scan "
     "counter)"),
])
def test_map_errors_name_the_field_the_value_and_what_was_expected(path, value, message):
    with pytest.raises(InputError) as err:
        parse_map(_with(path, value), 'register map m.yaml')
    text = str(err.value)
    assert text.startswith('register map m.yaml: ') and message in text, text
    assert '\n' not in text


def test_a_missing_map_file_is_named(tmp_path):
    with pytest.raises(InputError, match=r'--map .*nothere.yaml: no such file'):
        load_map(tmp_path / 'nothere.yaml')


def test_a_float32_on_input_registers_reads_with_function_4():
    data = _with(('signals', 'gv_setpoint', 'function'), 4)
    requests = parse_map(data).tick_requests()
    assert [(r.function, r.address, r.count) for r in requests] == \
        [(16, 0, 6), (3, 102, 1), (4, 100, 2)]


# -- codecs --------------------------------------------------------------------------------
def test_float32_known_words_in_both_word_orders():
    assert Float32Codec('big').encode(1.0) == [0x3F80, 0x0000]
    assert Float32Codec('little').encode(1.0) == [0x0000, 0x3F80]
    assert Float32Codec('big').encode(-2.5) == [0xC020, 0x0000]
    assert Float32Codec('little').decode([0x0000, 0xC020]) == -2.5


@settings(max_examples=300, deadline=None)
@given(value=st.floats(width=32, allow_nan=False, allow_infinity=False),
       order=st.sampled_from(['big', 'little']))
def test_float32_round_trip(value, order):
    codec = Float32Codec(order)
    words = codec.encode(value)
    assert all(0 <= w <= 0xFFFF for w in words) and len(words) == 2
    assert codec.decode(words) == float32_round(value) == value  # width=32: exact


@settings(max_examples=300, deadline=None)
@given(data=st.data(), kind=st.sampled_from(['int16', 'uint16']),
       scale=st.sampled_from([1.0, 0.001, 0.0001, 0.01, 2.0, -0.5]),
       offset=st.sampled_from([0.0, 50.0, -10.0]))
def test_int_round_trip_within_half_a_step(data, kind, scale, offset):
    codec = IntCodec(kind, scale, offset)
    low, high = (-32768, 32767) if kind == 'int16' else (0, 65535)
    ends = sorted([low * scale + offset, high * scale + offset])
    value = data.draw(st.floats(ends[0], ends[1], allow_nan=False))
    (word,) = codec.encode(value)
    assert 0 <= word <= 0xFFFF
    assert abs(codec.decode([word]) - value) <= abs(scale) / 2 + 1e-9 * max(1.0, abs(value))


def test_int16_negative_words_and_range_errors():
    codec = IntCodec('int16', 0.001, 50.0)  # mHz off 50 Hz
    assert codec.encode(49.999) == [0xFFFF] and codec.decode([0xFFFF]) == pytest.approx(49.999)
    with pytest.raises(CodecError, match=r'frequency: 90 does not fit int16 with scale 0.001 '
                                         r'and offset 50 \(raw 40000, expected -32768 to '
                                         r'32767\)'):
        codec.encode(90.0, 'frequency')
    with pytest.raises(CodecError, match='not finite'):
        IntCodec('uint16').encode(math.nan, 'power')


# -- the soft PLC's controller -------------------------------------------------------------
def test_pi_droop_step_response_is_the_closed_form():
    k, t_fb, ep, dt = 0.25, 31.0, 0.04, 0.01
    pi = PiDroop(load_gv=0.6, droop=ep, gain=k, feedback_time_s=t_fb, scan_s=dt)
    e_over_ep = 0.1 / 50.0 / ep  # 49.9 Hz held
    for n in range(6001):
        y = pi.step(49.9) - 0.6
        expected = e_over_ep * (1.0 - math.exp(-n * dt / ((1 + k) * t_fb)) / (1 + k))
        assert y == pytest.approx(expected, abs=1e-12), n
    # static droop on the GV basis: 0.1 Hz gives 0.002 / Ep = 0.05 pu in the end
    for _ in range(300_000):
        y = pi.step(49.9) - 0.6
    assert y == pytest.approx(0.05, abs=1e-6)
    off = PiDroop(load_gv=0.6, droop=ep, enabled=False)
    assert off.step(49.5) == 0.6


# -- the soft PLC on loopback --------------------------------------------------------------
def free_port():
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


@pytest.fixture
def soft_plc():
    regmap = load_map(EXAMPLE)
    plc = SoftPlc(regmap, load_gv=0.6, droop=0.04)
    port = free_port()
    ready = threading.Event()
    thread = threading.Thread(target=serve, args=(plc, '127.0.0.1', port, ready.set, 6.0),
                              daemon=True)
    thread.start()
    assert ready.wait(10)
    yield plc, PlcLink(regmap, '127.0.0.1', port)
    thread.join(10)


INPUTS = {'frequency': 49.9, 'power': 31.25, 'gv_position': 0.7512, 'runner_angle': 0.4}


@pytest.mark.parametrize('test,load,droop', [('fcr-n-sine:10', 0.75, 0.04),
                                              ('fcr-n-step', 0.6, 0.0133)])
def test_the_soft_plcs_pi_droop_is_the_model_governors_fcr_n_path(test, load, droop):
    # One FCR-N PI-droop, written twice (plc/pi_droop.py for the soft PLC, model/governor.py
    # for every in-process and graph run): stepped on the same frequency, at the unit's
    # stability tuning, the setpoints agree to rounding (seen: 6e-14 pu over the 21 min step).
    from kaplan_fcr_ros.sim import make_request, simulate
    from kaplan_fcr_ros.unit_config import UnitConfig
    unit = UnitConfig.load()
    assert unit.get('governor.feedback') == 'guide_vane'
    run = simulate(make_request(test, load, droop), progress=False)[0]
    plc = PiDroop(load, droop, unit.get('governor.stability.gain'),
                  unit.get('governor.stability.feedback_time_s'), scan_s=0.01)
    setpoints = np.array([plc.step(f) for f in run['frequency']])
    np.testing.assert_allclose(setpoints, run['gv_setpoint'], rtol=0, atol=1e-12)
    defaults = PiDroop()  # its defaults are the same tuning
    assert (defaults.gain, defaults.feedback_time_s) == (
        unit.get('governor.stability.gain'), unit.get('governor.stability.feedback_time_s'))


def test_the_soft_plc_answers_with_its_pi_droop(soft_plc):
    plc, link = soft_plc
    link.connect()
    link.setup({'load_gv': 0.75, 'droop_fcr_n': 0.04, 'fcr-n': True, 'fcr-d-up': False,
                'fcr-d-down': False})
    time.sleep(0.05)  # a few scans: the PLC has taken the load (the read sees the last scan)
    first = link.exchange(INPUTS)
    time.sleep(0.5)
    later = link.exchange(INPUTS)
    # what the bench wrote is what the PLC holds (float32 exact for 31.25; int16 at 1e-4)
    assert plc.value('power') == 31.25 and plc.value('gv_position') == pytest.approx(0.7512)
    assert plc.value('frequency') == float32_round(49.9)
    assert plc.settings['load_gv'] == 0.75 and plc.settings['droop'] == float32_round(0.04)
    # 49.9 Hz: the setpoint rises from the load; after 0.5 s about K/(1+K) of 0.05 pu
    # (0.01 pu, closed form above) and still below the static 0.05 pu
    assert 0.75 <= first.setpoint < later.setpoint < 0.8
    assert later.setpoint - 0.75 == pytest.approx(0.0101, abs=0.001)
    assert later.values['heartbeat'] - first.values['heartbeat'] >= 30  # 100 Hz scan
    assert 0 < first.round_trip_s < 0.5
    link.setup({'load_gv': 0.75, 'droop_fcr_n': 0.04, 'fcr-n': False, 'fcr-d-up': False,
                'fcr-d-down': False})
    time.sleep(0.1)
    assert link.exchange(INPUTS).setpoint == 0.75  # FCR-N off: the load (float32 exact)
    link.close()


def test_a_plc_that_is_not_there_is_named():
    port = free_port()
    link = PlcLink(load_map(EXAMPLE), '127.0.0.1', port)
    with pytest.raises(PlcError, match=rf'PLC 127.0.0.1:{port} \(unit 1\): cannot connect'):
        link.connect()


def test_a_value_the_map_cannot_carry_is_refused(soft_plc):
    _plc, link = soft_plc
    link.connect()
    with pytest.raises(CodecError, match=r'gv_position: 4 does not fit int16 with scale '
                                         r'0.0001'):
        link.exchange(dict(INPUTS, gv_position=4.0))
    link.close()


# -- the latency gate ----------------------------------------------------------------------
def test_summarize_counts_failed_samples_and_takes_percentiles():
    samples = [0.001] * 98 + [0.004, math.nan]
    s = summarize(samples)
    assert s['count'] == 100 and s['failed'] == 1
    assert s['median_s'] == 0.001 and s['max_s'] == 0.004
    # numpy's linear percentile of the 99 finite samples: rank 0.99 * 98 = 97.02, between the
    # 98th (0.001) and the 99th (0.004) sorted sample
    assert s['p99_s'] == pytest.approx(0.001 + 0.02 * 0.003)


def test_gate_names_the_figure_and_the_limit():
    limits = LatencyLimits(0.005, 0.02, 0.1, 0)
    ok, reason = gate('plc_io', {'count': 10, 'failed': 0, 'median_s': 0.001,
                                 'p99_s': 0.002, 'max_s': 0.003}, limits)
    assert reason is None and ok['within_limits'] is True and ok['max_p99_s'] == 0.02
    slow, reason = gate('plc_io', {'count': 10, 'failed': 2, 'median_s': 0.001,
                                   'p99_s': 0.025, 'max_s': 0.2}, limits)
    assert slow['within_limits'] is False
    assert reason == ('PLC I/O round trip (Modbus write + read per tick) too slow: p99 '
                      '25.00 ms (at most 20 ms allowed), max 200.00 ms (at most 100 ms '
                      'allowed), 2 of 10 ticks without an answer (at most 0 allowed)')
    _f, reason = gate('plc_io', None, limits)
    assert 'no measurement recorded (plc_io)' in reason


def test_score_run_puts_the_gate_in_the_result(sine10_run):
    meta = copy.deepcopy(sine10_run.metadata)
    record = {'count': 20000, 'failed': 0, 'median_s': 0.0004, 'p99_s': 0.001,
              'max_s': 0.004}
    t, signals = sine10_run.t, sine10_run.signals
    good = score_run(t, signals, dict(meta, latency={'plc_io': record}))
    assert good.evaluable and good.to_dict()['timing']['latency']['plc_io']['median_s'] == \
        0.0004
    slow = score_run(t, signals, dict(meta, latency={'plc_io': dict(record, max_s=0.3)}))
    assert not slow.evaluable and 'max 300.00 ms (at most 100 ms allowed)' in slow.notes[0]
    looser = EvaluationSettings(plc_io_max_s=0.5)
    assert score_run(t, signals, dict(meta, latency={'plc_io': dict(record, max_s=0.3)}),
                     looser).evaluable
