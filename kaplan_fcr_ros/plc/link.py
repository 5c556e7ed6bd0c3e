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

#: Default timeout of one Modbus request (s); the run's PLC timeout bounds the whole silence.
REQUEST_TIMEOUT_S = 0.1


class PlcError(RuntimeError):
    """The PLC did not answer, refused a request or sent what the map cannot read."""


@dataclass
class Exchange:
    """One tick's exchange: what was read and how long it took."""

    values: dict
    round_trip_s: float

    @property
    def setpoint(self):
        return self.values['gv_setpoint']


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
        self.client.close()

    def setup(self, values):
        """Write the once-only values (``load_gv``, ``droop``, the enable flags by product)."""
        self._run(self.setup_requests, values)

    def exchange(self, inputs):
        """Write ``inputs`` (frequency, ...) and read the setpoint: an :class:`Exchange`."""
        start = time.perf_counter()
        values = self._run(self.tick_requests, inputs)
        return Exchange(values, time.perf_counter() - start)

    def check(self, setup_values, inputs):
        """
        Every request of the map once, before a run: the set-up writes (``setup_values``),
        then a tick's writes (``inputs``: frequency, power...) and reads. Returns
        ``[(request, round trip s)]``; PlcError names the first that fails (an illegal
        address, too many registers, a connection another client holds...), so that a map
        that does not fit the PLC is said before any graph starts.
        """
        self.connect()
        values = dict(setup_values, **inputs)
        done = []
        for request in self.setup_requests + self.tick_requests:
            start = time.perf_counter()
            self._run([request], values)
            done.append((request, time.perf_counter() - start))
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
        names = '+'.join(e.name for e in request.entries)
        try:
            return method(*args)
        except ModbusFault as fault:
            raise PlcError(f'{self.name}: function {request.function} at address '
                           f'{request.address} ({names}): {fault}') from None


def setup_values(op):
    """The PLC's set-up values of a run, from its ``run/operating_point`` record: the initial
    GV opening, the FCR-N droop and the per-product enable flags."""
    droops = op.get('droops') or {}
    return {'load_gv': float(op.get('initial_gv') or 0.0),
            'droop': float(droops.get('fcr-n') or op.get('droop') or 0.0),
            'fcr-n': bool(op.get('fcr_n')), 'fcr-d-up': bool(op.get('fcr_d')),
            'fcr-d-down': bool(op.get('fcr_d'))}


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


__all__ = ['PlcLink', 'PlcError', 'Exchange', 'REQUEST_TIMEOUT_S', 'check_plc', 'setup_values']
