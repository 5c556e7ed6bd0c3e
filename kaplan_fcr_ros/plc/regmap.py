"""
The register-map file: where a governor PLC keeps each value the bench exchanges with it.

A YAML file (``config/plc/example_map.yaml`` is a complete one, ``config/plc/
plant_plc_map.yaml`` one with a control and status word, 32-bit integers and a tick echo;
docs/plc.md explains every key)::

    schema: 1
    port: 5020            # the PLC's Modbus TCP port (most PLCs: 502); --plc-port overrides
    unit_id: 1            # Modbus unit (device) id
    address_base: 0       # addresses below are 0-based protocol addresses (1: 1-based)
    signals:              # every tick: the bench writes these ...
      frequency:    {function: 16, address: 0, type: float32, word_order: big}   # Hz
      gv_position:  {function: 16, address: 2, type: int16, scale: 0.0001}       # pu
      power:        {function: 16, address: 4, type: float32, word_order: little} # MW
      gv_setpoint:  {function: 3, address: 100, type: float32}   # ... and reads this (pu)
      heartbeat:    {function: 3, address: 102, type: uint16}    # the PLC's scan counter
    setup:                # written once before the first tick (from run/operating_point)
      load_gv:     {function: 16, address: 10, type: float32}    # initial GV opening, pu
      droop_fcr_n: {function: 16, address: 12, type: float32}    # FCR-N droop, pu
    enable:               # enable flags, written once (1 = on)
      fcr-n:      {function: 5, address: 0}

``function`` is the Modbus function code the bench uses: writes 16 (write multiple
registers), 6 (write single register: one-register types only), 15 / 5 (coils: enable flags
only); reads 3 (holding registers) or 4 (input registers). ``address``: the protocol address
(0-based; ``address_base: 1`` for a map written 1-based; a number of the 4xxxx / 3xxxx
register numbering, such as 40101, is refused with the address it stands for unless
``address_base`` is given). ``type``: ``int16``, ``uint16``, ``int32``, ``uint32``
(``scale``, ``offset``: value = raw * scale + offset; 32-bit ones in ``word_order``),
``float32`` (``word_order`` big or little) or ``bits`` (a control or status word whose
``bits`` name each bit), see :mod:`.codec`. Only ``frequency`` and ``gv_setpoint`` are
required. Adjacent entries with the same function are sent as one request (at most
``max_registers_per_request``), so a map that keeps the written values together and the read
values together costs two requests a tick.

Every error names the file, the key, the value and what was expected (one line,
:class:`~kaplan_fcr_ros.errors.InputError`).
"""

import math
from dataclasses import dataclass, field
from pathlib import Path

from .. import PRODUCTS  # (per-product enable flags, written once before the first tick)
from ..errors import InputError
from .codec import WORD_ORDERS, BitsCodec, Float32Codec, IntCodec

#: Values the bench writes every tick (to the PLC), with their units; frequency is required.
#: ``tick``: the tick's number (which the PLC copies to ``tick_echo`` when it computes);
#: ``control``: the bench's control word (bits, :data:`CONTROL_BITS`).
WRITE_SIGNALS = {'frequency': 'Hz', 'gv_position': 'pu', 'runner_angle': 'pu', 'power': 'MW',
                 'tick': 'count', 'control': 'bits'}
#: Values the bench reads every tick (from the PLC); gv_setpoint is required. ``tick_echo``:
#: the tick number the setpoint was computed from; ``status``: the PLC's status word.
READ_SIGNALS = {'gv_setpoint': 'pu', 'heartbeat': 'count', 'tick_echo': 'count',
                'status': 'bits'}
#: Values written once before the first tick, one meaning each in every test: ``droop`` the
#: droop of the product under test (``droop`` of run/operating_point), ``droop_<product>``
#: each product's droop in the run (0 when it is off).
SETUP_VALUES = {'load_gv': 'pu', 'droop': 'pu', 'droop_fcr_n': 'pu', 'droop_fcr_d_up': 'pu',
                'droop_fcr_d_down': 'pu', 'droop_lfsm_o': 'pu', 'droop_lfsm_u': 'pu'}
#: Enable flags (``enable`` coils or registers, or bits of the control word): each product
#: on in the run, LFSM on, FCR-D mode shifting on.
ENABLES = tuple(PRODUCTS) + ('lfsm', 'mode_shifting')
#: Bits of the control word: remote (test) mode requested for the run, a watchdog the bench
#: toggles every tick, and the enables.
CONTROL_BITS = ('remote', 'watchdog') + ENABLES
#: Bits of the status word: the PLC in remote (test) mode (the handshake's answer, and held
#: through the run), a fault it reports, and its FCR-D performance modes (Requirement 13).
STATUS_BITS = ('remote', 'fault', 'performance_up', 'performance_down')
REQUIRED = ('frequency', 'gv_setpoint')
#: How long the bench waits for the PLC to confirm remote mode (s), unless the map says.
HANDSHAKE_TIMEOUT_S = 2.0

#: Function code -> (table, direction).
FUNCTIONS = {3: ('holding', 'read'), 4: ('input', 'read'), 6: ('holding', 'write'),
             16: ('holding', 'write'), 5: ('coil', 'write'), 15: ('coil', 'write')}
INT_TYPES = ('int16', 'uint16', 'int32', 'uint32')
TYPES = INT_TYPES + ('float32', 'bits')
TOP_KEYS = ('schema', 'port', 'unit_id', 'address_base', 'max_registers_per_request',
            'handshake_timeout_s', 'signals', 'setup', 'enable', 'description')
ENTRY_KEYS = ('function', 'address', 'type', 'scale', 'offset', 'word_order', 'bits',
              'description')
#: Register numbers of the 4xxxx / 3xxxx convention, by function (refused as addresses
#: unless the map gives ``address_base``): function -> (first number, its protocol address).
REGISTER_NUMBERS = {3: 40001, 6: 40001, 16: 40001, 4: 30001}
DEFAULT_PORT = 502
#: Most registers one Modbus request may write (FC16) or read (FC3/FC4).
MAX_WRITE, MAX_READ = 123, 125


@dataclass(frozen=True)
class Entry:
    """One mapped value: its name, function code, address and encoding."""

    name: str
    function: int
    address: int
    codec: object = None  # IntCodec / Float32Codec / BitsCodec; None for a coil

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
        if self.codec is None:
            return bool(registers[0])
        return self.codec.decode(registers)

    def bit(self, name):
        """The bit ``name`` of a control or status word, or None when not mapped."""
        bits = dict(self.codec.bits) if isinstance(self.codec, BitsCodec) else {}
        return bits.get(name)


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
    enable: dict = field(default_factory=dict)    # enable name -> Entry
    max_registers: int = MAX_READ                 # per request (the protocol's at most)
    handshake_timeout_s: float = HANDSHAKE_TIMEOUT_S
    address_base: int = 0

    def writes(self):
        return [e for n, e in self.signals.items() if n in WRITE_SIGNALS]

    def reads(self):
        return [e for n, e in self.signals.items() if n in READ_SIGNALS]

    def tick_requests(self):
        """The requests of one tick: the writes, then the reads (adjacent entries merged)."""
        return plan(self.writes(), self.max_registers) + plan(self.reads(), self.max_registers)

    def setup_requests(self):
        return plan(list(self.setup.values()) + list(self.enable.values()), self.max_registers)

    def control_bit(self, name):
        entry = self.signals.get('control')
        return None if entry is None else entry.bit(name)

    def status_bit(self, name):
        entry = self.signals.get('status')
        return None if entry is None else entry.bit(name)

    @property
    def handshake(self):
        """Whether the bench asks for remote mode (control bit) or checks it (status bit)."""
        return self.control_bit('remote') is not None or self.status_bit('remote') is not None

    def number(self, entry):
        """``entry``'s address as the map wrote it (in its ``address_base``)."""
        return entry.address + self.address_base

    def entries(self):
        return list(self.signals.values()) + list(self.setup.values()) + \
            list(self.enable.values())


def plan(entries, max_registers=MAX_READ):
    """Group entries into requests: same function, adjacent addresses (single-value
    functions 5 and 6 one request each), within the protocol's size limits and
    ``max_registers`` (a PLC's own limit per request)."""
    requests = []
    for entry in sorted(entries, key=lambda e: (e.function, e.address)):
        last = requests[-1] if requests else None
        limit = min(max_registers,
                    MAX_READ if FUNCTIONS[entry.function][1] == 'read' else MAX_WRITE)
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


def _address(source, key, value, function, base):
    """The protocol address of an entry's ``address`` (``base``: the map's address_base,
    None when it gives none)."""
    low = 1 if base == 1 else 0
    address = _int(source, key, value, low, 65535 + low)
    first = REGISTER_NUMBERS.get(function)
    if base is None and first is not None and first <= address < first + 10000:
        table = 'holding register' if first == 40001 else 'input register'
        raise _error(source, key, value,
                     f'a protocol address; {address} looks like {table} {address - first + 1} '
                     f'of the {str(first)[0]}xxxx numbering, protocol address '
                     f'{address - first}: write {address - first} (or {address - first + 1} '
                     'with address_base: 1; address_base: 0 takes it as written)')
    return address - low


def _bits(source, key, data, names):
    bits = data.get('bits')
    if not isinstance(bits, dict) or not bits:
        raise _error(source, f'{key}.bits', bits, 'a mapping of bit names to bit numbers 0 '
                     f'to 15 (names: {", ".join(names)})')
    taken = {}
    for name, bit in bits.items():
        if name not in names:
            raise _error(source, f'{key}.bits.{name}', bit, f'one of {", ".join(names)}')
        bit = _int(source, f'{key}.bits.{name}', bit, 0, 15)
        if bit in taken:
            raise _error(source, f'{key}.bits.{name}', bit, f'a bit of its own (bit {bit} is '
                         f'{taken[bit]}\'s)')
        taken[bit] = name
    return BitsCodec(tuple((name, bit) for bit, name in sorted(taken.items())))


def _entry(source, key, name, data, direction, coil_ok, base=None):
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
    address = _address(source, f'{key}.address', data['address'], function, base)
    if FUNCTIONS[function][0] == 'coil':
        for k in ('type', 'scale', 'offset', 'word_order', 'bits'):
            if k in data:
                raise _error(source, f'{key}.{k}', data[k], f'no {k} with a coil function '
                             f'({function}): a coil is on or off')
        return Entry(name, function, address, None)
    word = name in ('control', 'status')
    kind = data.get('type', 'bits' if word else 'uint16' if coil_ok else None)
    if word and kind != 'bits':
        raise _error(source, f'{key}.type', kind, 'bits (a control or status word names its '
                     'bits)')
    if not word and kind == 'bits':
        raise _error(source, f'{key}.type', kind, f'{" or ".join(TYPES[:-1])} (bits are for '
                     'the control and status words)')
    if kind not in TYPES:
        raise _error(source, f'{key}.type', kind, ' or '.join(TYPES))
    if kind != 'bits' and 'bits' in data:
        raise _error(source, f'{key}.bits', data['bits'], 'no bits with type ' + kind)
    if kind in ('float32', 'bits'):
        for k in ('scale', 'offset'):
            if k in data:
                raise _error(source, f'{key}.{k}', data[k], f'no {k} with {kind}' + (
                    ' (it carries the value itself); or an integer type'
                    if kind == 'float32' else ''))
    registers = 2 if kind in ('float32', 'int32', 'uint32') else 1
    order = data.get('word_order', 'big')
    if registers == 1 and 'word_order' in data:
        raise _error(source, f'{key}.word_order', data['word_order'],
                     'no word_order with a one-register type (float32, int32, uint32 only)')
    if order not in WORD_ORDERS:
        raise _error(source, f'{key}.word_order', order, ' or '.join(WORD_ORDERS))
    if registers == 2 and function == 6:
        raise _error(source, f'{key}.function', function, f'16 for a {kind} (two '
                     'registers; function 6 writes one)')
    if kind == 'float32':
        codec = Float32Codec(order)
    elif kind == 'bits':
        codec = _bits(source, key, data, CONTROL_BITS if name == 'control' else STATUS_BITS)
    else:
        codec = IntCodec(kind, _number(source, f'{key}.scale', data.get('scale', 1.0), True),
                         _number(source, f'{key}.offset', data.get('offset', 0.0)), order)
    if address + codec.registers - 1 > 65535:
        raise _error(source, f'{key}.address', data['address'], f'at most '
                     f'{65536 - codec.registers} for {kind}')
    return Entry(name, function, address, codec)


def _section(source, data, key, names, direction_of, coil_ok=False, base=None):
    section = data.get(key) or {}
    if not isinstance(section, dict):
        raise _error(source, key, section, 'a mapping of names to entries')
    out = {}
    for name, entry in section.items():
        if name not in names:
            raise _error(source, f'{key}.{name}', entry, f'one of {", ".join(names)}')
        out[name] = _entry(source, f'{key}.{name}', name, entry, direction_of(name), coil_ok,
                           base)
    return out


def _counter(source, signals, name):
    """``tick`` and ``tick_echo`` carry the tick number as is: uint16 or uint32, no scaling
    (it wraps at the type's range, which the bridge unwraps)."""
    entry = signals.get(name)
    if entry is None:
        return
    codec = entry.codec
    if codec.kind not in ('uint16', 'uint32') or codec.scale != 1 or codec.offset != 0:
        raise _error(source, f'signals.{name}.type', codec.kind, 'uint16 or uint32 without '
                     'scale or offset (the tick number as is)')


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
    base = data.get('address_base')
    if base is not None and (isinstance(base, bool) or base not in (0, 1)):
        raise _error(source, 'address_base', base, '0 (protocol addresses) or 1 (1-based)')
    most = _int(source, 'max_registers_per_request',
                data.get('max_registers_per_request', MAX_READ), 1, MAX_READ)
    wait = data.get('handshake_timeout_s', HANDSHAKE_TIMEOUT_S)
    if isinstance(wait, bool) or not isinstance(wait, (int, float)) or \
            not 0 < wait <= 60:
        raise _error(source, 'handshake_timeout_s', wait, 'seconds, more than 0, at most 60')
    names = dict(WRITE_SIGNALS, **READ_SIGNALS)
    signals = _section(source, data, 'signals', names,
                       lambda n: 'write' if n in WRITE_SIGNALS else 'read', base=base)
    for name in REQUIRED:
        if name not in signals:
            raise _error(source, f'signals.{name}', None, 'an entry (it is required)')
    beat = signals.get('heartbeat')
    if beat is not None and beat.codec.kind not in INT_TYPES:
        # A scan counter counts: a float one could hold NaN, which never equals itself and
        # so would never count as stuck (a PLC in STOP passed as alive).
        raise _error(source, 'signals.heartbeat.type', beat.codec.kind,
                     f'{", ".join(INT_TYPES)} (a scan counter)')
    _counter(source, signals, 'tick')
    _counter(source, signals, 'tick_echo')
    if 'tick_echo' in signals and 'tick' not in signals:
        raise _error(source, 'signals.tick', None, 'an entry beside tick_echo (the PLC echoes '
                     'the tick number the bench writes there)')
    setup = _section(source, data, 'setup', SETUP_VALUES, lambda n: 'write', base=base)
    enable = _section(source, data, 'enable', ENABLES, lambda n: 'write', coil_ok=True,
                      base=base)
    regmap = RegisterMap(source, unit_id, port, signals, setup, enable, most, float(wait),
                         base or 0)
    for entry in regmap.entries():
        if entry.size > most:
            raise _error(source, 'max_registers_per_request', most, f'at least {entry.size} '
                         f'({entry.name} takes {entry.size} registers)')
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
