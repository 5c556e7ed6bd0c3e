"""
The register-map file: where a governor PLC keeps each value the bench exchanges with it.

A YAML file (``config/plc/example_map.yaml`` is a complete one; docs/plc.md explains it)::

    schema: 1
    port: 5020            # the PLC's Modbus TCP port (most PLCs: 502); --plc-port overrides
    unit_id: 1            # Modbus unit (device) id
    signals:              # every tick: the bench writes these ...
      frequency:    {function: 16, address: 0, type: float32, word_order: big}   # Hz
      gv_position:  {function: 16, address: 2, type: int16, scale: 0.0001}       # pu
      runner_angle: {function: 16, address: 3, type: int16, scale: 0.0001}       # pu
      power:        {function: 16, address: 4, type: float32, word_order: little} # MW
      gv_setpoint:  {function: 3, address: 100, type: float32}   # ... and reads this (pu)
      heartbeat:    {function: 3, address: 102, type: uint16}    # the PLC's scan counter
    setup:                # written once before the first tick (from run/operating_point)
      load_gv: {function: 16, address: 10, type: float32}        # initial GV opening, pu
      droop:   {function: 16, address: 12, type: float32}        # FCR-N droop, pu
    enable:               # per-product enable flags, written once (1 = on)
      fcr-n:      {function: 5, address: 0}
      fcr-d-up:   {function: 5, address: 1}
      fcr-d-down: {function: 5, address: 2}

``function`` is the Modbus function code the bench uses: writes 16 (write multiple
registers), 6 (write single register: one-register types only), 15 / 5 (coils: enable flags
only); reads 3 (holding registers) or 4 (input registers). ``address`` is the 0-based
protocol address (register 40001 of a PLC's manual is address 0 with function 3). ``type``:
``int16``, ``uint16`` (``scale``, ``offset``: value = raw * scale + offset) or ``float32``
(``word_order`` big or little), see :mod:`.codec`. Only ``frequency`` and ``gv_setpoint``
are required; ``heartbeat``, when mapped, must change at least once per ``--plc-timeout``
or the run fails (a PLC in STOP still answers Modbus). Adjacent entries with the same
function are sent as one request, so a map that keeps the written values together and the
read values together costs two requests a tick.

Every error names the file, the key, the value and what was expected (one line,
:class:`~kaplan_fcr_ros.errors.InputError`).
"""

import math
from dataclasses import dataclass, field
from pathlib import Path

from .. import PRODUCTS  # (per-product enable flags, written once before the first tick)
from ..errors import InputError
from .codec import WORD_ORDERS, Float32Codec, IntCodec

#: Values the bench writes every tick (to the PLC), with their units; frequency is required.
WRITE_SIGNALS = {'frequency': 'Hz', 'gv_position': 'pu', 'runner_angle': 'pu', 'power': 'MW'}
#: Values the bench reads every tick (from the PLC); gv_setpoint is required.
READ_SIGNALS = {'gv_setpoint': 'pu', 'heartbeat': 'count'}
#: Values written once before the first tick.
SETUP_VALUES = {'load_gv': 'pu', 'droop': 'pu'}
REQUIRED = ('frequency', 'gv_setpoint')

#: Function code -> (table, direction).
FUNCTIONS = {3: ('holding', 'read'), 4: ('input', 'read'), 6: ('holding', 'write'),
             16: ('holding', 'write'), 5: ('coil', 'write'), 15: ('coil', 'write')}
TYPES = ('int16', 'uint16', 'float32')
TOP_KEYS = ('schema', 'port', 'unit_id', 'signals', 'setup', 'enable', 'description')
ENTRY_KEYS = ('function', 'address', 'type', 'scale', 'offset', 'word_order', 'description')
DEFAULT_PORT = 502
#: Most registers one Modbus request may write (FC16) or read (FC3/FC4).
MAX_WRITE, MAX_READ = 123, 125


@dataclass(frozen=True)
class Entry:
    """One mapped value: its name, function code, address and encoding."""

    name: str
    function: int
    address: int
    codec: object = None  # IntCodec / Float32Codec; None for a coil

    @property
    def table(self):
        return FUNCTIONS[self.function][0]

    @property
    def size(self):
        return 1 if self.codec is None else self.codec.registers

    def encode(self, value):
        if self.codec is None:
            return [bool(value)]
        return self.codec.encode(value, self.name)

    def decode(self, registers):
        return self.codec.decode(registers)


@dataclass(frozen=True)
class Request:
    """One Modbus request of an exchange: function, start address and the entries it holds."""

    function: int
    address: int
    count: int
    entries: tuple


@dataclass(frozen=True)
class RegisterMap:
    source: str
    unit_id: int
    port: int
    signals: dict = field(default_factory=dict)   # name -> Entry (write and read)
    setup: dict = field(default_factory=dict)     # name -> Entry
    enable: dict = field(default_factory=dict)    # product -> Entry

    def writes(self):
        return [e for n, e in self.signals.items() if n in WRITE_SIGNALS]

    def reads(self):
        return [e for n, e in self.signals.items() if n in READ_SIGNALS]

    def tick_requests(self):
        """The requests of one tick: the writes, then the reads (adjacent entries merged)."""
        return plan(self.writes()) + plan(self.reads())

    def setup_requests(self):
        return plan(list(self.setup.values()) + list(self.enable.values()))

    def entries(self):
        return list(self.signals.values()) + list(self.setup.values()) + \
            list(self.enable.values())


def plan(entries):
    """Group entries into requests: same function, adjacent addresses (single-value
    functions 5 and 6 one request each), within the protocol's size limits."""
    requests = []
    for entry in sorted(entries, key=lambda e: (e.function, e.address)):
        last = requests[-1] if requests else None
        limit = MAX_READ if FUNCTIONS[entry.function][1] == 'read' else MAX_WRITE
        if last is not None and last.function == entry.function and \
                entry.function not in (5, 6) and last.address + last.count == entry.address \
                and last.count + entry.size <= limit:
            requests[-1] = Request(last.function, last.address, last.count + entry.size,
                                   last.entries + (entry,))
        else:
            requests.append(Request(entry.function, entry.address, entry.size, (entry,)))
    return requests


def _error(source, key, value, expected):
    return InputError(f'{source}: {key}: {value!r}: expected {expected}')


def _int(source, key, value, low, high):
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise _error(source, key, value, f'an integer {low} to {high}')
    return value


def _number(source, key, value, nonzero=False):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or \
            not math.isfinite(value) or (nonzero and value == 0):
        raise _error(source, key, value, 'a finite number' + (', not 0' if nonzero else ''))
    return float(value)


def _entry(source, key, name, data, direction, coil_ok):
    if not isinstance(data, dict):
        raise _error(source, key, data, 'a mapping with function, address and type')
    for k in data:
        if k not in ENTRY_KEYS:
            raise _error(source, f'{key}.{k}', data[k], f'one of the keys {", ".join(ENTRY_KEYS)}')
    if 'function' not in data:
        raise _error(source, f'{key}.function', None, 'a Modbus function code')
    if 'address' not in data:
        raise _error(source, f'{key}.address', None, 'an integer 0 to 65535')
    allowed = [fc for fc, (table, d) in FUNCTIONS.items()
               if d == direction and (coil_ok or table != 'coil')]
    function = data['function']
    if isinstance(function, bool) or function not in allowed:
        what = {'read': 'read', 'write': 'write'}[direction]
        raise _error(source, f'{key}.function', function,
                     f'a {what} function code: {" or ".join(str(f) for f in sorted(allowed))}')
    address = _int(source, f'{key}.address', data['address'], 0, 65535)
    if FUNCTIONS[function][0] == 'coil':
        for k in ('type', 'scale', 'offset', 'word_order'):
            if k in data:
                raise _error(source, f'{key}.{k}', data[k], f'no {k} with a coil function '
                             f'({function}): a coil is on or off')
        return Entry(name, function, address, None)
    kind = data.get('type', 'uint16' if coil_ok else None)
    if kind not in TYPES:
        raise _error(source, f'{key}.type', kind, ' or '.join(TYPES))
    if kind == 'float32':
        for k in ('scale', 'offset'):
            if k in data:
                raise _error(source, f'{key}.{k}', data[k], f'no {k} with float32 (it carries '
                             'the value itself); or type int16 / uint16')
        order = data.get('word_order', 'big')
        if order not in WORD_ORDERS:
            raise _error(source, f'{key}.word_order', order, ' or '.join(WORD_ORDERS))
        codec = Float32Codec(order)
        if function == 6:
            raise _error(source, f'{key}.function', function, '16 for a float32 (two '
                         'registers; function 6 writes one)')
    else:
        if 'word_order' in data:
            raise _error(source, f'{key}.word_order', data['word_order'],
                         'no word_order with a one-register type (float32 only)')
        codec = IntCodec(kind, _number(source, f'{key}.scale', data.get('scale', 1.0), True),
                         _number(source, f'{key}.offset', data.get('offset', 0.0)))
    if address + codec.registers - 1 > 65535:
        raise _error(source, f'{key}.address', address, f'at most {65536 - codec.registers} '
                     f'for {kind}')
    return Entry(name, function, address, codec)


def _section(source, data, key, names, direction_of, coil_ok=False):
    section = data.get(key) or {}
    if not isinstance(section, dict):
        raise _error(source, key, section, 'a mapping of names to entries')
    out = {}
    for name, entry in section.items():
        if name not in names:
            raise _error(source, f'{key}.{name}', entry, f'one of {", ".join(names)}')
        out[name] = _entry(source, f'{key}.{name}', name, entry, direction_of(name), coil_ok)
    return out


def _check_overlaps(source, entries):
    taken = {}
    for entry in entries:
        for a in range(entry.address, entry.address + entry.size):
            other = taken.get((entry.table, a))
            if other is not None:
                raise InputError(f'{source}: {entry.name}: address {entry.address} '
                                 f'({entry.table} register {a}) is also {other}\'s: expected '
                                 'each value at addresses of its own')
            taken[(entry.table, a)] = entry.name


def parse_map(data, source='register map'):
    """A :class:`RegisterMap` from the parsed YAML ``data``; InputError naming the key."""
    if not isinstance(data, dict):
        raise _error(source, 'the file', type(data).__name__, 'a mapping (schema, signals, ...)')
    for k in data:
        if k not in TOP_KEYS:
            raise _error(source, k, data[k], f'one of the keys {", ".join(TOP_KEYS)}')
    if data.get('schema', 1) != 1:
        raise _error(source, 'schema', data.get('schema'), '1')
    unit_id = _int(source, 'unit_id', data.get('unit_id', 1), 0, 255)
    port = _int(source, 'port', data.get('port', DEFAULT_PORT), 1, 65535)
    names = dict(WRITE_SIGNALS, **READ_SIGNALS)
    signals = _section(source, data, 'signals', names,
                       lambda n: 'write' if n in WRITE_SIGNALS else 'read')
    for name in REQUIRED:
        if name not in signals:
            raise _error(source, f'signals.{name}', None, 'an entry (it is required)')
    beat = signals.get('heartbeat')
    if beat is not None and isinstance(beat.codec, Float32Codec):
        # A scan counter counts: a float one could hold NaN, which never equals itself and
        # so would never count as stuck (a PLC in STOP passed as alive).
        raise _error(source, 'signals.heartbeat.type', 'float32',
                     'int16 or uint16 (a scan counter)')
    setup = _section(source, data, 'setup', SETUP_VALUES, lambda n: 'write')
    enable = _section(source, data, 'enable', PRODUCTS, lambda n: 'write', coil_ok=True)
    regmap = RegisterMap(source, unit_id, port, signals, setup, enable)
    _check_overlaps(source, regmap.entries())
    return regmap


def load_map(path):
    """Read and check a register-map file."""
    from .. import safe_yaml
    path = Path(path)
    if not path.exists():  # anything else there (a device, a FIFO): the reader names it
        raise InputError(f'--map {path}: no such file; expected a register-map YAML file '
                         '(config/plc/example_map.yaml is one)')
    return parse_map(safe_yaml.load(path, 'register map'), f'register map {path}')
