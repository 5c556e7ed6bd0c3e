"""
The bench's side of a PLC link: a Modbus TCP client that, once a tick, writes the inputs and
reads the setpoint, and times the whole exchange.

The PLC is the server and the bench polls it (the usual arrangement: a governor PLC serves
its registers to SCADA and test sets, and needs no client configuration for the bench). The
round trip measured is from the first request sent to the last answer received, on a
monotonic clock (``time.perf_counter``): the I/O time the link adds to the control loop.
"""

import logging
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
        from pymodbus.client import ModbusTcpClient
        self.regmap = regmap
        self.host = host
        self.port = int(port or regmap.port)
        self.timeout_s = float(timeout_s)
        # pymodbus logs every failed request at error level; the bridge reports them itself.
        logging.getLogger('pymodbus').setLevel(logging.CRITICAL)
        self.client = ModbusTcpClient(host, port=self.port, timeout=self.timeout_s, retries=0,
                                      reconnect_delay=0, reconnect_delay_max=0)
        self.tick_requests = regmap.tick_requests()
        self.setup_requests = regmap.setup_requests()

    @property
    def name(self):
        return f'PLC {self.host}:{self.port} (unit {self.regmap.unit_id})'

    def connect(self):
        try:
            ok = self.client.connect()
        except Exception as exc:  # noqa: BLE001 (pymodbus raises several kinds)
            raise PlcError(f'{self.name}: cannot connect ({exc})') from None
        if not ok:
            raise PlcError(f'{self.name}: cannot connect (connection refused or no route; is '
                           'the PLC or `kaplan-fcr soft-plc` running on that address and port?)')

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

    def _run(self, requests, values):
        unit = self.regmap.unit_id
        got = {}
        for request in requests:
            if request.function in (3, 4):
                read = (self.client.read_holding_registers if request.function == 3 else
                        self.client.read_input_registers)
                response = self._call(request, read, request.address, count=request.count,
                                      device_id=unit)
                registers = list(response.registers)
                if len(registers) < request.count:
                    raise PlcError(f'{self.name}: function {request.function} at address '
                                   f'{request.address}: {len(registers)} registers for '
                                   f'{request.count} asked')
                for entry in request.entries:
                    offset = entry.address - request.address
                    got[entry.name] = entry.decode(registers[offset:offset + entry.size])
                continue
            words = []
            for entry in request.entries:
                if entry.name not in values:
                    raise PlcError(f'{self.name}: no value for {entry.name}')
                words += entry.encode(values[entry.name])
            if request.function == 16:
                self._call(request, self.client.write_registers, request.address, words,
                           device_id=unit)
            elif request.function == 6:
                self._call(request, self.client.write_register, request.address, words[0],
                           device_id=unit)
            elif request.function == 15:
                self._call(request, self.client.write_coils, request.address, words,
                           device_id=unit)
            else:
                self._call(request, self.client.write_coil, request.address, words[0],
                           device_id=unit)
        return got

    def _call(self, request, method, *args, **kwargs):
        names = '+'.join(e.name for e in request.entries)
        try:
            response = method(*args, **kwargs)
        except Exception as exc:  # noqa: BLE001 (ConnectionException, ModbusIOException, ...)
            raise PlcError(f'{self.name}: function {request.function} at address '
                           f'{request.address} ({names}) failed: {exc}') from None
        if response.isError():
            raise PlcError(f'{self.name}: function {request.function} at address '
                           f'{request.address} ({names}) answered with an exception: '
                           f'{response}')
        return response


__all__ = ['PlcLink', 'PlcError', 'Exchange', 'REQUEST_TIMEOUT_S']
