"""
Register maps of governor PLCs as they are laid out in the field (issue 24, item 6), without
ROS: 32-bit integers in either word order, control and status words of named bits, the
remote-mode handshake and the watchdog, the tick echo, set-up keys with one meaning per test,
an address base, a PLC's own limit of registers per request; and the soft PLC serving such a
map on loopback.

Expected words: a 32-bit integer is its two 16-bit halves, high first with ``word_order:
big`` ("ABCD"), low first with ``little`` ("CDAB"); 49.95 Hz as uint32 mHz is raw 49950 =
0x0000C31E. Droops: ``run/operating_point`` of the requests built here (docs/governor.md).
"""

import threading
import time

import pytest

from kaplan_fcr_ros.errors import InputError
from kaplan_fcr_ros.plc.codec import BitsCodec, CodecError, IntCodec
from kaplan_fcr_ros.plc.link import (PlcLink, PlcStateError, check_plc, setup_values,
                                     unwrap_tick)
from kaplan_fcr_ros.plc.regmap import load_map, parse_map
from kaplan_fcr_ros.plc.softplc import SoftPlc, serve
from kaplan_fcr_ros.ros.common import operating_point
from kaplan_fcr_ros.safe_yaml import load as load_yaml
from kaplan_fcr_ros.sim import make_request
from kaplan_fcr_ros.unit_config import PACKAGE_ROOT
from test_plc import edited, free_port

FIELD = PACKAGE_ROOT / 'config' / 'plc' / 'control_word_map.yaml'
EXAMPLE = PACKAGE_ROOT / 'config' / 'plc' / 'example_map.yaml'


# -- codecs ---------------------------------------------------------------------------------
def test_32_bit_integers_in_both_word_orders():
    mhz = IntCodec('uint32', 0.001, 0.0, 'big')
    assert mhz.encode(49.95) == [0x0000, 0xC31E] and mhz.decode([0x0000, 0xC31E]) == \
        pytest.approx(49.95, abs=1e-12)
    little = IntCodec('uint32', 0.001, 0.0, 'little')
    assert little.encode(49.95) == [0xC31E, 0x0000]
    # 70 000 needs the high word: 0x00011170
    assert IntCodec('uint32', word_order='big').encode(70000) == [0x0001, 0x1170]
    assert IntCodec('uint32', word_order='little').decode([0x1170, 0x0001]) == 70000
    signed = IntCodec('int32', 0.001, 0.0, 'little')  # kW
    assert signed.encode(-1.5) == [0xFA24, 0xFFFF] and signed.decode([0xFA24, 0xFFFF]) == \
        pytest.approx(-1.5, abs=1e-12)
    with pytest.raises(CodecError, match=r'power: -1 does not fit uint32'):
        IntCodec('uint32').encode(-1, 'power')
    with pytest.raises(CodecError, match=r'raw 2147483648, expected -2147483648 to '
                                         r'2147483647'):
        IntCodec('int32').encode(2 ** 31)
    # a counter wraps at its type's range, in its word order
    assert IntCodec('uint32', word_order='little').wrapped(2 ** 32 + 5) == [5, 0]
    assert IntCodec('uint16').wrapped(65537) == [1]


def test_a_bits_word_sets_and_reads_named_bits():
    codec = BitsCodec((('remote', 0), ('fault', 1), ('performance_up', 4)))
    assert codec.encode({'remote': True, 'performance_up': True}) == [0b10001]
    assert codec.decode([0b10010 | 0x8000]) == {'remote': False, 'fault': True,
                                                'performance_up': True}


def test_unwrap_tick_gives_the_latest_tick_with_the_echoed_remainder():
    assert unwrap_tick(70048, 70048 % 65536, 65536) == 70048
    assert unwrap_tick(70048, 70047 % 65536, 65536) == 70047
    assert unwrap_tick(65537, 65535, 65536) == 65535  # echoed before the wrap
    assert unwrap_tick(5, 5, 2 ** 32) == 5


# -- the map --------------------------------------------------------------------------------
def test_the_field_layout_map_loads_1_based_and_split_by_its_request_limit():
    regmap = load_map(FIELD)
    assert regmap.address_base == 1 and regmap.max_registers == 8 and regmap.unit_id == 3
    # 1-based in the file: address 1 is protocol address 0
    assert [(r.function, r.address, r.count) for r in regmap.tick_requests()] == \
        [(16, 0, 7), (3, 200, 6)]
    # four float32 set-up values (8 registers) are one request at the limit of 8
    assert [(r.function, r.address, r.count) for r in regmap.setup_requests()] == [(16, 20, 8)]
    assert regmap.control_bit('remote') == 0 and regmap.control_bit('watchdog') == 1
    assert regmap.status_bit('fault') == 1 and regmap.status_bit('performance_down') == 5
    assert regmap.handshake and regmap.handshake_timeout_s == 2.0
    smaller = load_yaml(FIELD)
    smaller['max_registers_per_request'] = 4
    regmap = parse_map(smaller, 'm.yaml')
    assert [(r.address, r.count) for r in regmap.setup_requests()] == [(20, 4), (24, 4)]
    assert [(r.address, r.count) for r in regmap.tick_requests()] == \
        [(0, 4), (4, 3), (200, 3), (203, 3)]


def _field(path, value):
    return edited(load_yaml(FIELD), path, value)


@pytest.mark.parametrize('path, value, message', [
    # the 4xxxx register numbering is not a protocol address (issue 24: 40101 was accepted)
    (('address_base',), KeyError, None),
    (('signals', 'tick', 'type'), 'int16',
     "signals.tick.type: 'int16': expected uint16 or uint32 without scale or offset"),
    (('signals', 'tick'), KeyError,
     'signals.tick: None: expected an entry beside tick_echo'),
    (('signals', 'control', 'type'), 'uint16',
     "signals.control.type: 'uint16': expected bits"),
    (('signals', 'control', 'bits', 'reboot'), 5,
     "signals.control.bits.reboot: 5: expected one of remote, watchdog, fcr-n"),
    (('signals', 'status', 'bits', 'fault'), 0,
     "signals.status.bits.fault: 0: expected a bit of its own (bit 0 is remote's)"),
    (('signals', 'status', 'bits', 'remote'), 16,
     'signals.status.bits.remote: 16: expected an integer 0 to 15'),
    (('signals', 'gv_position', 'type'), 'bits',
     "signals.gv_position.type: 'bits': expected int16 or uint16 or int32 or uint32 or "
     "float32 (bits are for the control and status words)"),
    (('signals', 'heartbeat', 'type'), 'float32',
     "signals.heartbeat.type: 'float32': expected int16, uint16, int32, uint32"),
    (('signals', 'power', 'function'), 6,
     'signals.power.function: 6: expected 16 for a int32'),
    (('max_registers_per_request',), 1,
     'max_registers_per_request: 1: expected at least 2 (frequency takes 2 registers)'),
    (('max_registers_per_request',), 126,
     'max_registers_per_request: 126: expected an integer 1 to 125'),
    (('address_base',), 2, 'address_base: 2: expected 0 (protocol addresses) or 1'),
    (('signals', 'frequency', 'address'), 0,
     'signals.frequency.address: 0: expected an integer 1 to 65536'),
    (('handshake_timeout_s',), 0, 'handshake_timeout_s: 0: expected seconds, more than 0'),
    (('setup', 'droop_fcr_x'), {'function': 16, 'address': 40},
     'setup.droop_fcr_x: '),
])
def test_field_map_errors_name_the_field_the_value_and_what_was_expected(path, value,
                                                                         message):
    data = _field(path, value)
    if message is None:  # the register numbering, without an address base
        data['signals']['gv_setpoint']['address'] = 40101
        with pytest.raises(InputError) as err:
            parse_map(data, 'register map m.yaml')
        assert str(err.value) == (
            'register map m.yaml: signals.gv_setpoint.address: 40101: expected a protocol '
            'address; 40101 looks like holding register 101 of the 4xxxx numbering, '
            'protocol address 100: write 100 (or 101 with address_base: 1; address_base: 0 '
            'takes it as written)')
        data['address_base'] = 0  # said explicitly: taken as written
        assert parse_map(data, 'm.yaml').signals['gv_setpoint'].address == 40101
        return
    with pytest.raises(InputError) as err:
        parse_map(data, 'register map m.yaml')
    text = str(err.value)
    assert text.startswith('register map m.yaml: ') and message in text, text
    assert '\n' not in text


def test_set_up_values_mean_one_thing_in_every_test():
    # `droop` is the droop of the product under test (run/operating_point's `droop`),
    # `droop_<product>` each product's own (0 = off). Before, `droop` was the FCR-N droop on
    # a combination ramp and the FCR-D droop on a plain one, and no key carried FCR-D's.
    sine = setup_values(operating_point(make_request('fcr-n-sine:10', 0.75, 0.04)))
    assert (sine['droop'], sine['droop_fcr_n'], sine['droop_fcr_d_up']) == (0.04, 0.04, 0.0)
    assert sine['fcr-n'] and not sine['fcr-d-up'] and not sine['mode_shifting']
    ramp = setup_values(operating_point(make_request('fcr-d-up-ramp', 0.6, 0.08)))
    assert (ramp['droop'], ramp['droop_fcr_n'], ramp['droop_fcr_d_up'],
            ramp['droop_fcr_d_down']) == (0.08, 0.0, 0.08, 0.08)
    both = setup_values(operating_point(make_request('fcr-d-up-ramp', 0.6, 0.08,
                                                     fcr_n_droop=0.04)))
    assert (both['droop'], both['droop_fcr_n'], both['droop_fcr_d_up']) == (0.08, 0.04, 0.08)
    assert both['fcr-n'] and both['fcr-d-up']


# -- the soft PLC serving the field layout ---------------------------------------------------
class LocalPlc(SoftPlc):
    """A PLC whose local/remote switch is at local: it never confirms remote mode (or, with
    ``leave_after`` scans, leaves it)."""

    def __init__(self, regmap, leave_after=0):
        super().__init__(regmap)
        self.leave_after = leave_after

    def scan(self, now=None):
        super().scan(now)
        if self.scans > self.leave_after:
            self.state['remote'] = False
            self._write_status()


def _serving(plc, seconds):
    """``plc`` on a free loopback port for ``seconds`` (each test's own span)."""
    port = free_port()
    ready = threading.Event()
    thread = threading.Thread(target=serve, args=(plc, '127.0.0.1', port, ready.set, seconds),
                              daemon=True)
    thread.start()
    assert ready.wait(10)
    return port, thread


OP = operating_point(make_request('fcr-n-sine:10', 0.75, 0.04))
INPUTS = {'frequency': 49.95, 'power': 31.25, 'gv_position': 0.7512}


def test_the_field_layout_round_trips_the_handshake_the_echo_and_the_release():
    regmap = load_map(FIELD)
    plc = SoftPlc(regmap, load_gv=0.6, droop=0.04)
    port, thread = _serving(plc, 1.5)
    link = PlcLink(regmap, '127.0.0.1', port)
    try:
        link.connect()
        link.setup(setup_values(OP))
        assert plc.state == {'remote': True, 'fault': False}  # asked, and confirmed
        time.sleep(0.05)
        assert plc.settings == {'load_gv': 0.75, 'droop': pytest.approx(0.04, abs=1e-8)}
        tick = 70000  # beyond uint16: the echo register wraps, the bench unwraps it
        first = link.exchange(INPUTS, tick)
        time.sleep(0.05)  # a few scans: the PLC has computed from tick 70000's values
        second = link.exchange(INPUTS, tick + 1)
        # what the bench wrote is what the PLC holds: mHz and kW exact, GV at 1e-4 pu
        assert plc.value('frequency') == pytest.approx(49.95, abs=1e-9)
        assert plc.value('power') == pytest.approx(31.25, abs=1e-9)
        assert plc.value('gv_position') == pytest.approx(0.7512, abs=1e-9)
        assert plc.value('control')['remote'] and plc.value('control')['fcr-n']
        # the setpoint answers the tick the scan computed it from: no later than the tick
        # written; second's is first's tick (scanned during the pause), or its own when a
        # scan fell between its write and its read
        assert first.tick <= tick and second.tick in (tick, tick + 1)
        assert 0.75 < second.setpoint < 0.8  # 49.95 Hz: the PI-droop opens
        assert second.status == {'remote': True, 'fault': False, 'performance_up': False,
                                 'performance_down': False}
        assert second.values['heartbeat'] > first.values['heartbeat']
        link.close()  # releases remote mode
        time.sleep(0.05)
        assert plc.value('control')['remote'] is False and plc.state['remote'] is False
    finally:
        link.client.close()
        thread.join(10)


def test_a_watchdog_that_stops_toggling_is_a_fault_the_bench_names():
    regmap = load_map(FIELD)
    plc = SoftPlc(regmap, watchdog_s=0.2)
    port, thread = _serving(plc, 1.5)
    link = PlcLink(regmap, '127.0.0.1', port)
    try:
        link.connect()
        link.setup(setup_values(OP))
        link.exchange(INPUTS, 0)
        time.sleep(0.4)  # the bench stalls: the watchdog bit stays for 0.4 s > 0.2 s
        with pytest.raises(PlcStateError, match=r'PLC 127.0.0.1:\d+ \(unit 3\): reports a '
                                                r'fault at tick 1 \(status bit 1 at address '
                                                r'206 on\)'):
            link.exchange(INPUTS, 1)
    finally:
        link.close()
        thread.join(10)


def test_a_plc_in_local_mode_is_refused_before_the_run_and_one_leaving_it_named():
    data = load_yaml(FIELD)
    data['handshake_timeout_s'] = 0.2
    regmap = parse_map(data, 'register map m.yaml')
    plc = LocalPlc(regmap)
    port, thread = _serving(plc, 1.0)
    try:
        started = time.monotonic()
        with pytest.raises(PlcStateError) as err:
            check_plc(regmap, '127.0.0.1', port, 0.1, OP)
        assert time.monotonic() - started < 1.5
        assert str(err.value) == (
            f'PLC 127.0.0.1:{port} (unit 3): not in remote mode: status bit 0 (address 206) '
            'still off 0.2 s after the bench set control bit 0')
    finally:
        thread.join(10)
    plc = LocalPlc(regmap, leave_after=100)
    port, thread = _serving(plc, 2.0)
    link = PlcLink(regmap, '127.0.0.1', port)
    try:
        link.connect()
        link.setup(setup_values(OP))  # remote, for 100 scans (1 s)
        time.sleep(1.5)
        with pytest.raises(PlcStateError, match=r'left remote mode at tick 7 \(status bit 0 '
                                                r'at address 206 off\)'):
            link.exchange(INPUTS, 7)
    finally:
        link.close()
        thread.join(10)


def test_plc_check_does_the_handshake_and_prints_every_request_as_the_map_wrote_it(capsys):
    from kaplan_fcr_ros.cli import main as cli_main
    regmap = load_map(FIELD)
    plc = SoftPlc(regmap)
    port, thread = _serving(plc, 1.0)
    try:
        assert cli_main(['plc', 'check', '--map', str(FIELD), '--plc-port', str(port)]) == 0
    finally:
        thread.join(10)
    out = capsys.readouterr().out
    name = f'PLC 127.0.0.1:{port} (unit 3)'
    assert f'{name}: remote mode confirmed: ok' in out
    assert (f'{name}: function 16 at address 1 (protocol address 0) '
            '(frequency+power+gv_position+tick+control): ok') in out
    assert (f'{name}: function 3 at address 201 (protocol address 200) '
            '(gv_setpoint+tick_echo+heartbeat+status): ok') in out
    assert f'every entry of {FIELD} answered (4 steps)' in out
    assert plc.state['remote'] is False  # released after the check


def test_a_map_of_before_with_droop_still_sets_the_soft_plcs_droop():
    # Maps written before the per-product keys name the droop `droop`; for the FCR-N tests
    # the soft PLC runs it is the FCR-N droop, as before (backwards compatible).
    data = load_yaml(EXAMPLE)
    data['setup']['droop'] = data['setup'].pop('droop_fcr_n')
    regmap = parse_map(data, 'old map')
    plc = SoftPlc(regmap, load_gv=0.6, droop=0.05)
    port, thread = _serving(plc, 1.0)
    link = PlcLink(regmap, '127.0.0.1', port)
    try:
        link.connect()
        link.setup(setup_values(OP))
        time.sleep(0.05)
        assert plc.settings == {'load_gv': 0.75, 'droop': pytest.approx(0.04, abs=1e-8)}
    finally:
        link.close()
        thread.join(10)
