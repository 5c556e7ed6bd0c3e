"""
A soft PLC: a Modbus TCP server (pymodbus) that runs the FCR-N PI-droop (:mod:`.pi_droop`)
on its own fixed 100 Hz scan, with its registers where a register map puts them.

What a governor PLC does, in one process: clients (the bench's bridge) write the inputs
(frequency, GV position, runner angle, power; once, the load, droop and enable flags) into its
memory; every scan it reads them, steps the controller and writes the GV setpoint and a scan
counter (``heartbeat``) back; clients read those whenever they like. The scan keeps its own
clock (a fixed schedule from the first scan, ``time.monotonic``), independent of the
clients, as a PLC's cycle does.

The load and droop come from the command line until a client writes them (the bench does,
from the run's operating point, when the map has a ``setup`` entry for them: ``load_gv``, and
``droop_fcr_n`` or else ``droop``); a change resets the controller (bumpless at the new load).
An ``fcr-n`` enable (coil, or bit of the control word) written 0 turns the FCR-N controller
off (setpoint = load). The soft PLC runs the FCR-N controller only: on an FCR-D test it gives
the FCR-N response.

With a control and a status word in the map it behaves as a governor PLC in a test set-up
does: its status ``remote`` bit follows the control word's ``remote`` request; while remote, a
control ``watchdog`` bit that stops toggling for ``watchdog_s`` sets the status ``fault`` bit
(until remote is released). With ``tick`` and ``tick_echo`` mapped, each scan copies the tick
number it computed from to ``tick_echo``.

``kaplan-fcr soft-plc --map FILE`` runs one (:func:`serve`).
"""

import asyncio
import math
import time

from .pi_droop import PiDroop

SCAN_S = 0.01
#: A control watchdog bit unchanged this long while remote sets the fault bit (s).
WATCHDOG_S = 1.0


class SoftPlc:
    """The PLC's memory, scan and controller for one register map."""

    def __init__(self, regmap, load_gv=0.6, droop=0.04, gain=0.25, feedback_time_s=31.0,
                 scan_s=SCAN_S, watchdog_s=WATCHDOG_S):
        self.regmap = regmap
        self.scan_s = float(scan_s)
        self.watchdog_s = float(watchdog_s)
        self.state = {'remote': self.regmap.control_bit('remote') is None, 'fault': False}
        self.watchdog = None  # (bit, scan time it last changed)
        self.settings = dict(load_gv=float(load_gv), droop=float(droop))
        self.gain, self.feedback_time_s = float(gain), float(feedback_time_s)
        self.memory = {'holding': {}, 'input': {}, 'coil': {}}
        self.written = set()  # names of the entries a client has written
        self.scans = 0
        self.late_scans = 0
        self.max_lateness_s = 0.0
        self.requests = 0
        self.controller = self._controller()
        self._write('gv_setpoint', self.controller.load_gv)
        self._write('heartbeat', 0)
        self._write_status()

    def _enabled(self):
        entry = self.regmap.enable.get('fcr-n')
        if entry is not None and entry.name in self.written:
            return bool(self._read_raw(entry)[0])
        if self.regmap.control_bit('fcr-n') is not None and 'control' in self.written:
            return self.value('control')['fcr-n']
        return True

    def _controller(self):
        return PiDroop(self.settings['load_gv'], self.settings['droop'], self.gain,
                       self.feedback_time_s, self.scan_s, self._enabled())

    # -- memory ------------------------------------------------------------------------
    def _read_raw(self, entry):
        table = self.memory[entry.table]
        return [table.get(a, 0) for a in range(entry.address, entry.address + entry.size)]

    def _entry(self, name):
        return self.regmap.signals.get(name) or self.regmap.setup.get(name)

    def value(self, name):
        """The engineering value of a mapped entry as the PLC holds it."""
        entry = self._entry(name)
        return entry.decode(self._read_raw(entry))

    def _write(self, name, value):
        entry = self._entry(name)
        if entry is None:
            return
        if entry.name in ('heartbeat', 'tick_echo'):
            words = entry.codec.wrapped(value)
        else:
            words = entry.encode(value)
        table = self.memory[entry.table]
        for i, word in enumerate(words):
            table[entry.address + i] = word

    def on_request(self, function, address, values):
        """A client's write: the values land in memory (the entries touched are marked)."""
        from .regmap import FUNCTIONS
        self.requests += 1
        table = FUNCTIONS[function][0]
        for i, v in enumerate(values):
            self.memory[table][address + i] = bool(v) if table == 'coil' else int(v)
        end = address + len(values)
        for entry in self.regmap.entries():
            if entry.table == table and address < entry.address + entry.size and \
                    entry.address < end:
                self.written.add(entry.name)

    def registers(self, function, address, count):
        table = self.memory['holding' if function == 3 else 'input']
        return [table.get(a, 0) for a in range(address, address + count)]

    # -- scan --------------------------------------------------------------------------
    def _write_status(self):
        if 'status' in self.regmap.signals:
            self._write('status', self.state)

    def _follow_control(self, now):
        """The control word: remote mode as asked; the watchdog while remote."""
        if 'control' not in self.written:
            return
        control = self.value('control')
        if self.regmap.control_bit('remote') is not None:
            if control['remote'] and not self.state['remote']:
                self.watchdog = None
            if not control['remote']:
                self.state['fault'] = False  # released: a new request starts clean
            self.state['remote'] = control['remote']
        if self.regmap.control_bit('watchdog') is None or not self.state['remote']:
            return
        bit = control['watchdog']
        if self.watchdog is None or self.watchdog[0] != bit:
            self.watchdog = (bit, now)
        elif now - self.watchdog[1] > self.watchdog_s:
            self.state['fault'] = True

    def scan(self, now=None):
        """One PLC cycle: read the inputs, step the controller, write the outputs."""
        self._follow_control(time.monotonic() if now is None else now)
        changed = False
        targets = {'load_gv': 'load_gv', 'droop': 'droop'}
        if 'droop_fcr_n' in self.written:
            targets['droop'] = 'droop_fcr_n'  # the product's own droop before the tested one
        for name, source in targets.items():
            if source in self.written:
                value = self.value(source)
                if math.isfinite(value) and value != self.settings[name] and \
                        (name != 'droop' or value > 0):
                    self.settings[name] = value
                    changed = True
        if self._enabled() != self.controller.enabled:
            changed = True
        if changed:
            self.controller = self._controller()
        frequency = self.value('frequency') if 'frequency' in self.written else 50.0
        tick = self.value('tick') if 'tick' in self.written else 0
        self._write('gv_setpoint', self.controller.step(frequency))
        self._write('tick_echo', tick)
        self.scans += 1
        self._write('heartbeat', self.scans)
        self._write_status()

    async def run_scans(self, stop_after_s=None):
        first = time.monotonic()
        k = 0
        while stop_after_s is None or time.monotonic() - first < stop_after_s:
            due = first + k * self.scan_s
            now = time.monotonic()
            if now < due:
                await asyncio.sleep(due - now)
                now = time.monotonic()
            lateness = now - due
            self.max_lateness_s = max(self.max_lateness_s, lateness)
            if lateness > self.scan_s:
                self.late_scans += 1
            self.scan()
            k += 1

    # -- server ------------------------------------------------------------------------
    def device(self):
        """The pymodbus device serving this memory (holding, input registers and coils)."""
        from pymodbus.simulator import DataType, SimData, SimDevice

        def span(table):
            ends = [e.address + e.size for e in self.regmap.entries() if e.table == table]
            return max(ends or [1]) + 1

        coils = -(-span('coil') // 16) * 16

        async def action(function, start, address, count, registers, values):
            if values is not None:
                self.on_request(function, address, values)
            elif function in (3, 4):
                self.requests += 1
                registers[address - start:address - start + count] = \
                    self.registers(function, address, count)
            return None

        blocks = ([SimData(0, count=coils, values=False, datatype=DataType.BITS)],
                  [SimData(0, count=16, values=False, datatype=DataType.BITS)],
                  [SimData(0, count=span('holding'), values=0, datatype=DataType.REGISTERS)],
                  [SimData(0, count=span('input'), values=0, datatype=DataType.REGISTERS)])
        return SimDevice(id=self.regmap.unit_id, simdata=blocks, action=action)


async def _serve(plc, host, port, ready=None, stop_after_s=None):
    import logging

    from pymodbus.server import ModbusTcpServer
    logging.getLogger('pymodbus').setLevel(logging.CRITICAL)
    server = ModbusTcpServer(plc.device(), address=(host, port))
    try:
        await server.serve_forever(background=True)  # listening on return
    except RuntimeError:
        raise OSError(f'soft PLC: cannot listen on {host}:{port} (in use, or not an address '
                      'of this machine)') from None
    scans = asyncio.create_task(plc.run_scans(stop_after_s))
    if ready is not None:
        ready()
    try:
        await scans
    finally:
        scans.cancel()
        await server.shutdown()


def serve(plc, host='127.0.0.1', port=None, ready=None, stop_after_s=None):
    """Serve ``plc`` on ``host:port`` (default: the map's port) until interrupted."""
    asyncio.run(_serve(plc, host, int(port or plc.regmap.port), ready, stop_after_s))
