"""
Engineering values to and from 16-bit Modbus registers.

Modbus carries 16-bit registers, each sent high byte first. A value is either

- ``int16`` / ``uint16``: one register, ``raw = round((value - offset) / scale)``, so
  ``value = raw * scale + offset`` (a PLC's usual fixed-point scaling, e.g. Hz with
  ``scale: 0.001`` and ``offset: 50`` gives the deviation in mHz); a value whose raw number
  does not fit the register type is refused (:class:`CodecError`), never wrapped;
- ``float32``: IEEE 754 single precision in two registers, ``word_order: big`` (the high
  word first, "ABCD", the Modbus convention) or ``little`` (the low word first, "CDAB", as
  many PLCs store it).

Registers are plain ints 0..65535, as pymodbus takes and gives them.
"""

import math
import struct
from dataclasses import dataclass

INT_RANGES = {'int16': (-32768, 32767), 'uint16': (0, 65535)}
WORD_ORDERS = ('big', 'little')


class CodecError(ValueError):
    """A value that the register encoding cannot carry (out of range, not finite)."""


@dataclass(frozen=True)
class IntCodec:
    """One register, fixed point: ``value = raw * scale + offset``."""

    kind: str = 'int16'
    scale: float = 1.0
    offset: float = 0.0

    registers = 1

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
        return [raw & 0xFFFF]

    def decode(self, registers):
        raw = int(registers[0]) & 0xFFFF
        if self.kind == 'int16' and raw >= 0x8000:
            raw -= 0x10000
        return raw * self.scale + self.offset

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
        high, low = struct.unpack('>HH', struct.pack('>f', value))
        return [high, low] if self.word_order == 'big' else [low, high]

    def decode(self, registers):
        first, second = (int(r) & 0xFFFF for r in registers[:2])
        high, low = (first, second) if self.word_order == 'big' else (second, first)
        return struct.unpack('>f', struct.pack('>HH', high, low))[0]

    def resolution(self):
        return 0.0


def float32_round(value):
    """``value`` as float32 would carry it (what a float32 register gives back)."""
    return struct.unpack('>f', struct.pack('>f', float(value)))[0]
