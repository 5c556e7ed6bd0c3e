"""
The bench's side of a PLC link: a Modbus TCP client that, once a tick, writes the inputs and
reads the setpoint, and times the whole exchange.

The PLC is the server and the bench polls it (the usual arrangement: a governor PLC serves
its registers to SCADA and test sets, and needs no client configuration for the bench). The
round trip measured is from the first request sent to the last answer received, on a
monotonic clock (``time.perf_counter``): the I/O time the link adds to the control loop.
"""

import time
from dataclasses import dataclass

from .regmap import ENABLES, Request

#: Default timeout of one Modbus request (s); the run's PLC timeout bounds the whole silence.
REQUEST_TIMEOUT_S = 0.1


#: How often the bench reads the status word while it waits for remote mode (s).
HANDSHAKE_POLL_S = 0.02


class PlcError(RuntimeError):
    """The PLC did not answer, refused a request or sent what the map cannot read."""


class PlcStateError(PlcError):
    """The PLC answered, and its status word says it cannot run the test: a fault, or out
    of remote (test) mode. Ends a run at once (no retry can mend it)."""


@dataclass
class Exchange:
    """One tick's exchange: what was read, the tick it answers, how long it took."""

    values: dict
    round_trip_s: float
    tick: int = 0  # the tick the setpoint was computed for (the PLC's echo, or this one)

    @property
    def setpoint(self):
        return self.values['gv_setpoint']

    @property
    def status(self):
        return self.values.get('status') or {}


def unwrap_tick(tick, echo, modulus):
    """The tick number ``echo`` (a register's ``tick mod modulus``) stands for: the latest
    tick at or before ``tick`` with that remainder."""
    return int(tick) - (int(tick) - int(echo)) % int(modulus)


class PlcLink:
    """Modbus TCP client for one PLC and its register map (``regmap``)."""

    def __init__(self, regmap, host='127.0.0.1', port=None, timeout_s=REQUEST_TIMEOUT_S):
        from .modbus import ModbusTcp
        self.regmap = regmap
        self.host = host
        self.port = int(port or regmap.port)
        self.timeout_s = float(timeout_s)
        # A strict client (plc/modbus.py): every answer checked against its request, each
        # fault named at once (pymodbus's client matched answers itself and said only "No
        # response received" after its timeout for a wrong transaction or unit id).
        self.client = ModbusTcp(host, self.port, regmap.unit_id, self.timeout_s)
        self.tick_requests = regmap.tick_requests()
        self.setup_requests = regmap.setup_requests()
        # The control word: remote mode asked for from the handshake until the release,
        # the watchdog bit toggled at every exchange, the run's enables.
        self.control = {'remote': False, 'watchdog': False}

    @property
    def name(self):
        return f'PLC {self.host}:{self.port} (unit {self.regmap.unit_id})'

    def connect(self):
        try:
            self.client.connect()
        except OSError as exc:
            raise PlcError(f'{self.name}: cannot connect ({exc}: connection refused or no '
                           'route; is the PLC or `kaplan-fcr soft-plc` running on that address '
                           'and port?)') from None

    def close(self):
        self.release()
        self.client.close()

    def setup(self, values):
        """Before the run: the handshake (:meth:`handshake`), then the once-only values
        (``load_gv``, the droops, the enable flags)."""
        self.handshake(values)
        self._run(self.setup_requests, values)

    def handshake(self, values):
        """
        Remote (test) mode, when the map has it: the control word written with ``remote``
        on (and the run's enables from ``values``), then the status word read until its
        ``remote`` bit is on, at most the map's ``handshake_timeout_s``; a fault bit on, or
        no confirmation in time, is a :class:`PlcStateError` naming the bit. Returns the
        seconds it took (0 without a handshake).
        """
        regmap = self.regmap
        self.control.update({k: bool(values.get(k)) for k in ENABLES})
        if not regmap.handshake and 'control' not in regmap.signals:
            return 0.0
        start = time.perf_counter()
        self.control['remote'] = True
        control = regmap.signals.get('control')
        if control is not None:
            self._write_control()
        status = regmap.signals.get('status')
        if status is None:
            return time.perf_counter() - start
        request = _alone(status)
        deadline = time.monotonic() + regmap.handshake_timeout_s
        while True:
            word = self._run([request], {})['status']
            self._check_fault(word, 'before the run')
            if regmap.status_bit('remote') is None or word['remote']:
                return time.perf_counter() - start
            if time.monotonic() > deadline:
                asked = ('after the bench set control bit '
                         f'{regmap.control_bit("remote")}' if control is not None
                         else '(the map has no control word: set it on the PLC)')
                raise PlcStateError(
                    f'{self.name}: not in remote mode: status bit {regmap.status_bit("remote")}'
                    f' (address {regmap.number(status)}) still off '
                    f'{regmap.handshake_timeout_s:g} s {asked}')
            time.sleep(HANDSHAKE_POLL_S)

    def keepalive(self):
        """Between the set-up and the first tick (a graph takes seconds to start): the
        control word written with the watchdog toggled, so that a PLC's watchdog does not
        expire before the run. Nothing to do without a watchdog bit."""
        control = self.regmap.signals.get('control')
        if control is None or self.regmap.control_bit('watchdog') is None:
            return
        self.control['watchdog'] = not self.control['watchdog']
        self._write_control()

    def _write_control(self):
        """The control word alone, as ``self.control`` holds it (one request)."""
        self._run([_alone(self.regmap.signals['control'])], {'control': self.control})

    def release(self):
        """After the run: the control word written with remote mode off (best effort: the
        PLC may be gone). Nothing to do without a control word."""
        control = self.regmap.signals.get('control')
        if control is None or not self.control.get('remote'):
            return
        self.control = {'remote': False, 'watchdog': False}
        try:
            self._write_control()
        except PlcError:
            pass

    def exchange(self, inputs, tick=0):
        """Write ``inputs`` (frequency, ...; the tick number and the control word added)
        and read the setpoint: an :class:`Exchange`. A status word saying fault, or out of
        remote mode, is a :class:`PlcStateError`."""
        regmap = self.regmap
        values = dict(inputs)
        if 'tick' in regmap.signals:
            values['tick'] = tick % regmap.signals['tick'].codec.modulus
        if 'control' in regmap.signals:
            self.control['watchdog'] = not self.control['watchdog']
            values['control'] = self.control
        start = time.perf_counter()
        got = self._run(self.tick_requests, values)
        took = time.perf_counter() - start
        answered = tick
        if 'tick_echo' in got:
            answered = unwrap_tick(tick, got['tick_echo'],
                                   regmap.signals['tick_echo'].codec.modulus)
        if 'status' in got:
            self._check_fault(got['status'], f'at tick {tick}')
            if regmap.status_bit('remote') is not None and not got['status']['remote']:
                raise PlcStateError(
                    f'{self.name}: left remote mode at tick {tick} (status bit '
                    f'{regmap.status_bit("remote")} at address '
                    f'{regmap.number(regmap.signals["status"])} off): the PLC no longer '
                    'follows the bench')
        return Exchange(got, took, answered)

    def _check_fault(self, word, when):
        bit = self.regmap.status_bit('fault')
        if bit is not None and word.get('fault'):
            raise PlcStateError(f'{self.name}: reports a fault {when} (status bit {bit} at '
                                f'address {self.regmap.number(self.regmap.signals["status"])}'
                                ' on)')

    def check(self, setup_values, inputs):
        """
        Every request of the map once, before a run: the handshake (when mapped), the
        set-up writes (``setup_values``), then a tick's writes (``inputs``: frequency,
        power...) and reads, and the release of remote mode. Returns ``[(what, round trip
        s)]``; PlcError names the first that fails (an illegal address, too many registers,
        a connection another client holds, remote mode not confirmed...), so that a map
        that does not fit the PLC is said before any graph starts.
        """
        self.connect()
        done = []
        if self.regmap.handshake or 'control' in self.regmap.signals:
            took = self.handshake(setup_values)
            what = ('remote mode confirmed' if self.regmap.status_bit('remote') is not None
                    else 'remote mode requested' if self.regmap.control_bit('remote')
                    is not None else 'control word written')
            done.append((what, took))
        values = dict(setup_values, **inputs)
        for request in self.setup_requests:
            start = time.perf_counter()
            self._run([request], values)
            done.append((describe(request, self.regmap), time.perf_counter() - start))
        for request in self.tick_requests:
            start = time.perf_counter()
            self._run([request], dict(values, tick=0, control=self.control))
            done.append((describe(request, self.regmap), time.perf_counter() - start))
        self.release()
        return done

    def _run(self, requests, values):
        got = {}
        for request in requests:
            if request.function in (3, 4):
                registers = self._call(request, self.client.read, request.function,
                                       request.address, request.count)
                for entry in request.entries:
                    offset = entry.address - request.address
                    got[entry.name] = entry.decode(registers[offset:offset + entry.size])
                continue
            words = []
            for entry in request.entries:
                if entry.name not in values:
                    raise PlcError(f'{self.name}: no value for {entry.name}')
                words += entry.encode(values[entry.name])
            self._call(request, self.client.write, request.function, request.address, words)
        return got

    def _call(self, request, method, *args):
        from .modbus import ModbusFault
        try:
            return method(*args)
        except ModbusFault as fault:
            raise PlcError(f'{self.name}: {describe(request, self.regmap)}: {fault}') from None


def _alone(entry):
    """A request of ``entry`` by itself (the control or status word outside a tick's)."""
    return Request(entry.function, entry.address, entry.size, (entry,))


def describe(request, regmap=None):
    """``function 3 at address 100 (gv_setpoint+heartbeat)``: a request as the map wrote
    it (its address in the map's ``address_base``; the protocol address beside it when
    that differs)."""
    names = '+'.join(e.name for e in request.entries)
    base = regmap.address_base if regmap is not None else 0
    where = f'address {request.address + base}' + (
        f' (protocol address {request.address})' if base else '')
    return f'function {request.function} at {where} ({names})'


def setup_values(op):
    """
    The PLC's set-up values of a run, from its ``run/operating_point`` record, one meaning
    each in every test: ``load_gv`` the initial GV opening; ``droop`` the droop of the
    product under test (the record's ``droop``); ``droop_<product>`` each product's droop in
    the run (0 = off); the enables: each product, LFSM and FCR-D mode shifting on or off.
    """
    droops = op.get('droops') or {}
    values = {'load_gv': float(op.get('initial_gv') or 0.0),
              'droop': float(op.get('droop') or droops.get('fcr-n') or 0.0),
              'fcr-n': bool(op.get('fcr_n')), 'fcr-d-up': bool(op.get('fcr_d')),
              'fcr-d-down': bool(op.get('fcr_d')), 'lfsm': bool(op.get('lfsm')),
              'mode_shifting': bool(op.get('mode_shifting'))}
    for product in ('fcr-n', 'fcr-d-up', 'fcr-d-down', 'lfsm-o', 'lfsm-u'):
        values['droop_' + product.replace('-', '_')] = float(droops.get(product) or 0.0)
    return values


def check_plc(regmap, host, port, timeout_s, op):
    """
    ``kaplan-fcr plc check`` and the launcher's check before a run: every entry of the map
    read or written once (the set-up for operating point ``op``; a tick at 50 Hz with the
    plant at the operating point). Returns ``(link name, [(request, round trip s)])``;
    PlcError names the first request that fails and why.
    """
    link = PlcLink(regmap, host, port, timeout_s)
    try:
        load = float(op.get('initial_gv') or 0.0)
        inputs = {'frequency': 50.0, 'power': float(op.get('baseline_mw') or 0.0),
                  'gv_position': load, 'runner_angle': load}
        return link.name, link.check(setup_values(op), inputs)
    finally:
        link.close()


__all__ = ['PlcLink', 'PlcError', 'PlcStateError', 'Exchange', 'REQUEST_TIMEOUT_S', 'check_plc',
           'describe', 'setup_values', 'unwrap_tick']
