"""
Engineering values to and from 16-bit Modbus registers.

Modbus carries 16-bit registers, each sent high byte first. A value is either

- ``int16`` / ``uint16``: one register, ``raw = round((value - offset) / scale)``, so
  ``value = raw * scale + offset`` (a PLC's usual fixed-point scaling, e.g. Hz with
  ``scale: 0.001`` and ``offset: 50`` gives the deviation in mHz); a value whose raw number
  does not fit the register type is refused (:class:`CodecError`), never wrapped;
- ``int32`` / ``uint32``: the same fixed point in two registers (a DINT / UDINT, e.g. the
  frequency as uint32 mHz: ``scale: 0.001``), ``word_order`` as for float32;
- ``float32``: IEEE 754 single precision in two registers, ``word_order: big`` (the high
  word first, "ABCD", the Modbus convention) or ``little`` (the low word first, "CDAB", as
  many PLCs store it);
- ``bits``: one register of named bits (a control or status word), bit 0 the least
  significant; the value is a dict of bit name -> bool.

Registers are plain ints 0..65535, as pymodbus takes and gives them.
"""

import math
import struct
from dataclasses import dataclass

INT_RANGES = {'int16': (-32768, 32767), 'uint16': (0, 65535),
              'int32': (-2 ** 31, 2 ** 31 - 1), 'uint32': (0, 2 ** 32 - 1)}
WORD_ORDERS = ('big', 'little')


class CodecError(ValueError):
    """A value that the register encoding cannot carry (out of range, not finite)."""


def _split(raw32, word_order):
    high, low = (raw32 >> 16) & 0xFFFF, raw32 & 0xFFFF
    return [high, low] if word_order == 'big' else [low, high]


def _join(registers, word_order):
    first, second = (int(r) & 0xFFFF for r in registers[:2])
    high, low = (first, second) if word_order == 'big' else (second, first)
    return (high << 16) | low


@dataclass(frozen=True)
class IntCodec:
    """Fixed point, one register (int16 / uint16) or two (int32 / uint32, in
    ``word_order``): ``value = raw * scale + offset``."""

    kind: str = 'int16'
    scale: float = 1.0
    offset: float = 0.0
    word_order: str = 'big'

    @property
    def registers(self):
        return 2 if self.kind.endswith('32') else 1

    @property
    def modulus(self):
        """How many raw values the register type holds (2 ** 16 or 2 ** 32)."""
        return 1 << (16 * self.registers)

    def encode(self, value, name='value'):
        value = float(value)
        if not math.isfinite(value):
            raise CodecError(f'{name}: {value!r} cannot be sent as {self.kind} (not finite)')
        raw = round((value - self.offset) / self.scale)
        low, high = INT_RANGES[self.kind]
        if not low <= raw <= high:
            raise CodecError(f'{name}: {value:g} does not fit {self.kind} with scale '
                             f'{self.scale:g} and offset {self.offset:g} (raw {raw}, expected '
                             f'{low} to {high}): change the scale or offset in the map')
        if self.registers == 2:
            return _split(raw & 0xFFFFFFFF, self.word_order)
        return [raw & 0xFFFF]

    def wrapped(self, count):
        """The registers of the integer ``count`` modulo the type's range (a counter that
        wraps, as a PLC's does), scale and offset not applied."""
        raw = int(count) % self.modulus
        return _split(raw, self.word_order) if self.registers == 2 else [raw]

    def raw(self, registers):
        """The register type's integer (signed for int16 / int32)."""
        raw = _join(registers, self.word_order) if self.registers == 2 else \
            int(registers[0]) & 0xFFFF
        if self.kind.startswith('int') and raw >= self.modulus // 2:
            raw -= self.modulus
        return raw

    def decode(self, registers):
        return self.raw(registers) * self.scale + self.offset

    def resolution(self):
        return abs(self.scale)


@dataclass(frozen=True)
class Float32Codec:
    """Two registers, IEEE 754 single precision, high word first (``big``) or last."""

    word_order: str = 'big'

    kind = 'float32'
    registers = 2

    def encode(self, value, name='value'):
        value = float(value)
        if math.isfinite(value) and abs(value) > 3.4028234663852886e38:
            raise CodecError(f'{name}: {value:g} does not fit float32')
        return _split(struct.unpack('>I', struct.pack('>f', value))[0], self.word_order)

    def decode(self, registers):
        return struct.unpack('>f', struct.pack('>I', _join(registers, self.word_order)))[0]

    def resolution(self):
        return 0.0


@dataclass(frozen=True)
class BitsCodec:
    """One register of named bits: ``bits`` maps a name to its bit (0 = least significant).
    Encodes a dict of name -> bool (a bit not given is 0); decodes to one."""

    bits: tuple  # ((name, bit), ...)

    kind = 'bits'
    registers = 1

    def encode(self, value, name='value'):
        word = 0
        for bit_name, bit in self.bits:
            if value.get(bit_name):
                word |= 1 << bit
        return [word]

    def decode(self, registers):
        word = int(registers[0]) & 0xFFFF
        return {bit_name: bool(word >> bit & 1) for bit_name, bit in self.bits}

    def bit(self, name):
        return dict(self.bits)[name]


def float32_round(value):
    """``value`` as float32 would carry it (what a float32 register gives back)."""
    return struct.unpack('>f', struct.pack('>f', float(value)))[0]
