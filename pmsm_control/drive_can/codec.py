"""Fast encoder/decoder of one DBC message, compiled from cantools' Message at load time.

Why: cantools' ``Message.encode``/``decode`` cost 6-19 us per frame (dicts of
signal names, per-signal conversion objects, bitstruct, the strict checks), which
at 1 kHz and three frames per sample is a large share of drive_bridge's core. The
frames of config/pmsm_drive.dbc need a handful of shifts, masks and one multiply
per signal. This module writes exactly that code, per message, from the cantools
objects (start bit, length, byte order, signedness, scale, offset,
minimum/maximum, choices), so the DBC stays the only place the layout is written
down: change the DBC, and the next load compiles a different codec.

Two layouts (chosen per message, both generated from the same signal facts):

- ``struct``: every signal is a whole byte-aligned 8/16/32/64-bit field (one byte
  order for the multi-byte ones) or lies inside one byte; one precompiled
  ``struct.Struct`` packs the frame, sub-byte signals are shifted into their byte.
- ``bits``: anything else (24-bit fields, fields across byte boundaries, mixed
  byte orders). The frame is one integer (``int.from_bytes``, little-endian for
  Intel signals, big-endian for Motorola ones) and each signal is a precomputed
  shift and mask, with two's-complement sign extension for signed signals.

Arithmetic is cantools' own, operation for operation, so the bytes and decoded
values are identical to ``Message.encode(scaling=True)`` /
``Message.decode(decode_choices=False)``: raw = round((value - offset) / scale)
(Python's round: nearest LSB, ties to even), value = raw * scale + offset; for
integer scale and offset cantools' divmod form. test/test_can_codec.py checks
this bit-exactly against cantools.

Checks on encoding (the semantics of DriveProtocol): a value must be finite and
inside the signal's [minimum, maximum] (the raw field's range where the DBC gives
none); ``clamp=True`` saturates it to the range end instead of raising
SignalRangeError, which names ``Message.signal``. As in cantools' strict mode, a
value whose raw code is one of the signal's choices (VAL_) passes the range
check. Not supported, rejected with a ProtocolError naming message and signal
when compiling: multiplexed and container messages, IEEE float signals, and a
[minimum, maximum] that the field cannot hold. ``decode`` expects exactly the
DBC's length of data: the caller checks the DLC (DriveProtocol.decode does).
"""
from __future__ import annotations

import dataclasses
import math
import struct
from dataclasses import dataclass


class ProtocolError(ValueError):
    """A frame that cannot be encoded or must not be used; the message says why."""


class SignalRangeError(ProtocolError):
    """A value outside the range the signal can carry (or not finite)."""


_STRUCT_CODE = {8: 'b', 16: 'h', 32: 'i', 64: 'q'}   # signed; .upper() is unsigned


@dataclass(frozen=True)
class SignalLayout:
    """Where one signal sits in the frame and how it scales, taken from cantools."""

    name: str
    length: int          # bits
    signed: bool
    big_endian: bool     # Motorola
    shift: int           # LSB position in the frame as an integer of the signal's byte order
    scale: float
    offset: float
    conversion: str      # 'identity' | 'integer' | 'linear' (cantools' conversion class)
    lo: float            # encodable range, scaled units
    hi: float
    choices: frozenset   # raw codes with a name (VAL_); they pass the range check

    @property
    def mask(self) -> int:
        return (1 << self.length) - 1


def _layout(msg, sig) -> SignalLayout:
    where = f'{msg.name}.{sig.name}'
    if sig.is_float:
        raise ProtocolError(f'{where}: IEEE float signals are not supported by the codec')
    if sig.length < 1:
        raise ProtocolError(f'{where}: length {sig.length}')
    nbits = 8 * msg.length
    if sig.byte_order == 'big_endian':
        # DBC start bit of a Motorola signal = its MSB, numbered byte*8 + bit (bit 7 =
        # the byte's MSB). In the frame read as one big-endian integer, the signal is
        # contiguous and its MSB is at bit nbits - 1 - network_msb.
        network_msb = 8 * (sig.start // 8) + 7 - sig.start % 8
        shift = nbits - network_msb - sig.length
    else:
        shift = sig.start            # Intel: the start bit is the LSB, byte*8 + bit
    if shift < 0 or shift + sig.length > nbits:
        raise ProtocolError(f'{where}: bits do not fit in the {msg.length}-byte frame')
    # The rule of cantools' BaseConversion.factory (choices or not): scale 1 and offset
    # 0 -> identity (raw ints as they are); integer scale and offset -> integer
    # arithmetic (ints out); else float arithmetic.
    scale, offset = sig.conversion.scale, sig.conversion.offset
    if scale == 0:
        raise ProtocolError(f'{where}: scale 0')
    if scale == 1 and offset == 0:
        kind = 'identity'
    elif float(scale).is_integer() and float(offset).is_integer():
        kind, scale, offset = 'integer', int(scale), int(offset)
    else:
        kind = 'linear'
    field = SignalLayout(sig.name, sig.length, bool(sig.is_signed),
                         sig.byte_order == 'big_endian', shift, scale, offset, kind,
                         0, 0, frozenset(sig.choices or ()))
    raw_lo, raw_hi = _raw_range(field)
    ends = sorted((raw_lo * scale + offset, raw_hi * scale + offset))
    lo = ends[0] if sig.minimum is None else sig.minimum
    hi = ends[1] if sig.maximum is None else sig.maximum
    layout = dataclasses.replace(field, lo=lo, hi=hi)
    for end in (lo, hi):
        raw = _to_raw(layout, end)
        if not raw_lo <= raw <= raw_hi:
            raise ProtocolError(f'{where}: range [{lo:g}, {hi:g}] needs raw {raw}, the '
                                f'{sig.length}-bit {"signed" if sig.is_signed else "unsigned"}'
                                f' field holds {raw_lo}..{raw_hi}')
    return layout


def _raw_range(s: SignalLayout) -> tuple[int, int]:
    """Raw codes the field can hold: two's complement if signed."""
    if s.signed:
        return -(1 << (s.length - 1)), (1 << (s.length - 1)) - 1
    return 0, (1 << s.length) - 1


def _to_raw(s: SignalLayout, value: float) -> int:
    """cantools' numeric_scaled_to_raw, for the slow paths (the fast path inlines it)."""
    if s.conversion == 'identity':
        return round(value)
    if s.conversion == 'integer':
        return _integer_raw(value, s.offset, s.scale)
    return round((value - s.offset) / s.scale)


def _integer_raw(value, offset: int, scale: int) -> int:
    # LinearIntegerConversion.numeric_scaled_to_raw: exact when the division is.
    raw = value - offset
    quotient, remainder = divmod(raw, scale)
    return round(quotient if remainder == 0 else raw / scale)


def _struct_layout(n_bytes: int, layouts: list[SignalLayout]):
    """A struct format for the frame, or None if some signal does not fit one.

    Returns (format, [(field index, bit shift in the field, sub-byte?) per signal]).
    A whole field is an 8/16/32/64-bit signal starting at bit 0 of a byte; a
    sub-byte signal lies inside one byte and shares that byte's 'B' field with
    other sub-byte signals. Bytes no signal uses are pad bytes ('x', encoded 0).
    """
    fields: dict[int, tuple[str, int]] = {}     # first byte -> (struct code, bytes)
    covered: set[int] = set()                   # bytes some field uses
    shared: set[int] = set()                    # bytes whose 'B' holds sub-byte signals
    orders: set[str] = set()
    placed = []
    for s in layouts:
        if s.big_endian:   # shift counts from the LSB of the big-endian frame integer
            first, last = n_bytes - 1 - (s.shift + s.length - 1) // 8, n_bytes - 1 - s.shift // 8
        else:
            first, last = s.shift // 8, (s.shift + s.length - 1) // 8
        bit = s.shift % 8
        sub = first == last and s.length < 8
        if sub:
            if first in covered and first not in shared:
                return None                      # the byte is part of a whole field
            shared.add(first)
            fields[first] = ('B', 1)
        elif bit == 0 and s.length in _STRUCT_CODE:
            span = set(range(first, last + 1))
            if span & covered:
                return None                      # two fields on one byte
            code = _STRUCT_CODE[s.length]
            fields[first] = (code if s.signed else code.upper(), s.length // 8)
            if s.length > 8:
                orders.add('>' if s.big_endian else '<')
        else:
            return None
        covered.add(first) if sub else covered.update(range(first, last + 1))
        placed.append((first, bit, s, sub))
    if len(orders) > 1:
        return None                              # one struct has one byte order
    fmt, index, b = (orders.pop() if orders else '<'), {}, 0
    while b < n_bytes:
        if b in fields:
            code, size = fields[b]
            index[b] = len(index)
            fmt += code
            b += size
        else:
            fmt += 'x'
            b += 1
    return fmt, [(index[first], bit, sub) for first, bit, _, sub in placed]


class MessageCodec:
    """Compiled encoder/decoder of one cantools Message; see the module docstring.

    ``encode(v0, v1, ..., clamp=False) -> bytes`` takes the scaled values in
    ``signals`` order; ``decode(data) -> tuple`` returns them in that order (an
    instance of ``result`` if given, a tuple subclass such as a NamedTuple).
    ``source`` is the generated Python code, ``kind`` 'struct' or 'bits'.
    """

    def __init__(self, msg, order: tuple[str, ...] | None = None, *,
                 result: type | None = None, kind: str | None = None):
        if msg.is_container:
            raise ProtocolError(f'{msg.name}: container messages are not supported')
        if msg.is_multiplexed():
            raise ProtocolError(f'{msg.name}: multiplexed messages are not supported')
        order = tuple(order) if order is not None else tuple(s.name for s in msg.signals)
        have = {s.name: s for s in msg.signals}
        if sorted(order) != sorted(have):
            raise ProtocolError(f'{msg.name}: signals {tuple(have)}, asked for {order}')
        self.name, self.frame_id, self.length = msg.name, msg.frame_id, msg.length
        self.signals = order
        self.layouts = tuple(_layout(msg, have[n]) for n in order)
        packed = _struct_layout(self.length, list(self.layouts)) if kind != 'bits' else None
        self._packed = packed
        if kind == 'struct' and packed is None:
            raise ProtocolError(f'{msg.name}: layout does not fit a struct.Struct')
        self.kind = 'struct' if packed else 'bits'
        ns = {'_bad': self._bad, '_float': float, '_round': round, '_int': int,
              '_fround': float.__round__,
              '_integer_raw': _integer_raw, '_from_bytes': int.from_bytes,
              '_new': tuple.__new__, '_cls': result}
        if packed:
            self.struct = struct.Struct(packed[0])
            ns['_pack'], ns['_unpack'] = self.struct.pack, self.struct.unpack
        self.source = self._encoder_source() + '\n' + self._decoder_source(result)
        exec(compile(self.source, f'<codec {msg.name}>', 'exec'), ns)  # noqa: S102
        self.encode, self.decode = ns['encode'], ns['decode']

    # ---- code generation ------------------------------------------------------------
    def _encoder_source(self) -> str:
        args = ''.join(f'x{i}, ' for i in range(len(self.layouts)))
        lines = [f'def encode({args}clamp=False):']
        for i, s in enumerate(self.layouts):
            lines.append(f'    # {s.name}: {s.length} bit {"signed" if s.signed else "unsigned"}'
                         f' {"Motorola" if s.big_endian else "Intel"}, x {s.scale!r} + '
                         f'{s.offset!r}, [{s.lo!r}, {s.hi!r}]')
            if s.conversion == 'linear':
                lines.append(f'    x{i} = _float(x{i})')
            lines.append(f'    if not {s.lo!r} <= x{i} <= {s.hi!r}:')
            lines.append(f'        x{i} = _bad({i}, x{i}, clamp)')
            if s.conversion == 'identity':   # round(int) is the int, and costs 90 ns
                lines.append(f'    r{i} = x{i} if x{i}.__class__ is _int else _round(x{i})')
            elif s.conversion == 'integer':
                lines.append(f'    r{i} = _integer_raw(x{i}, {s.offset!r}, {s.scale!r})')
            else:
                num = f'(x{i} - {s.offset!r})' if s.offset != 0 else f'x{i}'
                # A float: float.__round__ is round() without its dispatch (half the time).
                lines.append(f'    r{i} = _fround({num} / {s.scale!r})')
        if self._packed is not None:
            fmt, where = self._packed
            parts: list[list[str]] = [[] for _ in range(len(fmt) - 1 - fmt.count('x'))]
            for i, (s, (f, shift, sub)) in enumerate(zip(self.layouts, where)):
                term = f'r{i}' if not sub else f'r{i} & {s.mask}'
                parts[f].append(f'({term}) << {shift}' if shift else term)
            lines.append(f'    return _pack({", ".join(" | ".join(p) for p in parts)})')
            return '\n'.join(lines) + '\n'
        n = self.length
        for big in (False, True):
            terms = [(f'(r{i} & {s.mask}) << {s.shift}' if s.shift else f'r{i} & {s.mask}')
                     for i, s in enumerate(self.layouts) if s.big_endian == big]
            if terms or not big and not self.layouts:
                lines.append(f'    {"be" if big else "le"} = {" | ".join(terms) or "0"}')
        if self.layouts and all(s.big_endian for s in self.layouts):
            lines.append(f'    return be.to_bytes({n}, "big")')
        elif not any(s.big_endian for s in self.layouts):   # (also: no signals at all)
            lines.append(f'    return le.to_bytes({n}, "little")')
        else:   # both byte orders: OR the big-endian image into the little-endian one
            lines.append(f'    return (le | _from_bytes(be.to_bytes({n}, "big"), "little"))'
                         f'.to_bytes({n}, "little")')
        return '\n'.join(lines) + '\n'

    def _decoder_source(self, result) -> str:
        lines = ['def decode(data):']
        raws = []
        if self._packed is not None:
            fmt, where = self._packed
            names = [f'f{j}' for j in range(len(fmt) - 1 - fmt.count('x'))]
            lines.append(f'    {"".join(n + ", " for n in names)}= _unpack(data)' if names
                         else '    _unpack(data)')
            for s, (f, shift, sub) in zip(self.layouts, where):
                if not sub:
                    raws.append((names[f], False))          # struct did the sign
                else:
                    raws.append((f'{names[f]} >> {shift} & {s.mask}' if shift
                                 else f'{names[f]} & {s.mask}', s.signed))
        else:
            if any(not s.big_endian for s in self.layouts):
                lines.append('    le = _from_bytes(data, "little")')
            if any(s.big_endian for s in self.layouts):
                lines.append('    be = _from_bytes(data, "big")')
            for s in self.layouts:
                v = 'be' if s.big_endian else 'le'
                raws.append((f'{v} >> {s.shift} & {s.mask}' if s.shift else f'{v} & {s.mask}',
                             s.signed))
        values = []
        for s, (raw, sign) in zip(self.layouts, raws):
            if sign:                                    # two's complement of `length` bits
                top = 1 << (s.length - 1)
                raw = f'(({raw}) ^ {top}) - {top}'
            if s.conversion == 'identity':
                values.append(raw)
                continue
            if not raw.isidentifier():
                raw = f'({raw})'
            if s.conversion == 'linear' and s.offset == 0 and s.scale > 0:
                values.append(f'{raw} * {s.scale!r}')      # + 0 changes nothing here
            else:
                values.append(f'{raw} * {s.scale!r} + {s.offset!r}')
        tup = f'({", ".join(values)}{"," if len(values) == 1 else ""})'
        lines.append(f'    return _new(_cls, {tup})' if result is not None else
                     f'    return {tup}')
        return '\n'.join(lines) + '\n'

    # ---- slow path of encode: the value is outside the fast range check -------------
    def _bad(self, i: int, value, clamp: bool):
        s = self.layouts[i]
        if not math.isfinite(value):
            raise SignalRangeError(f'{self.name}.{s.name}: not finite ({value!r})')
        if s.choices and _to_raw(s, value) in s.choices and \
                _raw_range(s)[0] <= _to_raw(s, value) <= _raw_range(s)[1]:
            return value                       # a named raw code: cantools accepts it
        if clamp:
            return min(max(value, s.lo), s.hi)
        raise SignalRangeError(f'{self.name}.{s.name}: {value:g} outside '
                               f'[{s.lo:g}, {s.hi:g}]')
