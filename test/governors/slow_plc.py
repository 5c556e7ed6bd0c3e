#!/usr/bin/env python3
"""
The soft PLC with a fault, on loopback:

- ``slow``: every second setpoint read answered after ``ARG`` ms (issue 27's attack: a PLC
  whose I/O median and p99 look fine while its mean exchange exceeds a tick);
- ``serve5``: the setpoint register serves 5.0 pu from ``ARG`` s after the frequency first
  moved 0.01 Hz from 50 Hz (issue 27: outside the contract's 0..1 pu);
- ``zero``: the setpoint register holds 0.0 until the frequency first moves 0.01 Hz from
  50 Hz (issue 24: a PLC that does not start at the operating point).

    python3 test/governors/slow_plc.py PORT FAULT [ARG]

Prints ``soft PLC: ... on 127.0.0.1:PORT`` once it listens (as ``kaplan-fcr soft-plc``).
"""

import asyncio
import signal
import sys
import time
from pathlib import Path

from kaplan_fcr_ros.plc.regmap import load_map
from kaplan_fcr_ros.plc.softplc import SoftPlc, serve

MAP = Path(__file__).resolve().parents[2] / 'config' / 'plc' / 'example_map.yaml'


class SlowPlc(SoftPlc):
    def __init__(self, regmap, fault, arg):
        super().__init__(regmap)
        self.fault, self.arg = fault, arg
        self.slow_s = arg / 1000.0 if fault == 'slow' else 0.0
        self.reads = 0
        self.first_frequency_at = None
        self.moved = False

    def scan(self):
        super().scan()
        if 'frequency' not in self.written:
            return
        now = time.monotonic()
        if not self.moved and abs(self.value('frequency') - 50.0) > 0.01:
            self.moved, self.first_frequency_at = True, now  # the test signal under way
        if self.fault == 'serve5' and self.moved and now - self.first_frequency_at >= self.arg:
            self._write('gv_setpoint', 5.0)
        if self.fault == 'zero' and not self.moved:
            self._write('gv_setpoint', 0.0)

    def device(self):
        device = super().device()
        answer = device.action

        async def slow(function, start, address, count, registers, values):
            if values is None and function in (3, 4) and self.slow_s:
                self.reads += 1
                if self.reads % 2 == 0:
                    await asyncio.sleep(self.slow_s)
            return await answer(function, start, address, count, registers, values)
        device.action = slow
        return device


def main():
    port, fault = int(sys.argv[1]), sys.argv[2]
    arg = float(sys.argv[3]) if len(sys.argv) > 3 else 17.0
    plc = SlowPlc(load_map(MAP), fault, arg)

    def stop(_signum, _frame):
        raise KeyboardInterrupt
    signal.signal(signal.SIGTERM, stop)
    try:
        serve(plc, '127.0.0.1', port, lambda: print(
            f'soft PLC: {MAP} on 127.0.0.1:{port}, fault {fault} {arg:g}', flush=True))
    except KeyboardInterrupt:
        pass


if __name__ == '__main__':
    main()
