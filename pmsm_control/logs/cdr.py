"""CDR (XCDR1, as ROS 2 serializes) decoding of the message types the logs carry.

A serialized ROS 2 message is a 4-byte encapsulation header (``00 01`` little endian,
``00 00`` big endian, then two option bytes) and the CDR body; primitives are aligned
to their size counted from the start of the body, strings are a uint32 length
(including the NUL) and the bytes, sequences a uint32 count and the elements.
Fast, explicit decoders for std_msgs/Float64, std_msgs/Float64MultiArray and
diagnostic_msgs/DiagnosticArray (what this package logs); any other type goes
through mcap-ros2-support's schema-driven decoder. Pure Python, no rclpy.
"""
from __future__ import annotations

import struct


class CdrError(ValueError):
    """A payload that is not valid CDR for the expected type."""


class _Cursor:
    __slots__ = ('buf', 'base', 'pos', 'end', 'e')

    def __init__(self, buf, start: int, end: int):
        if end - start < 4:
            raise CdrError('payload shorter than the CDR encapsulation header')
        kind = buf[start + 1]
        if buf[start] != 0 or kind not in (0, 1):
            raise CdrError(f'unsupported CDR encapsulation {bytes(buf[start:start + 2]).hex()}')
        self.buf, self.base, self.pos, self.end = buf, start + 4, start + 4, end
        self.e = '<' if kind == 1 else '>'

    def _align(self, n: int) -> None:
        self.pos += (-(self.pos - self.base)) % n

    def _take(self, fmt: str, size: int):
        self._align(size)
        if self.pos + size > self.end:
            raise CdrError('payload ends inside a field')
        value = struct.unpack_from(self.e + fmt, self.buf, self.pos)[0]
        self.pos += size
        return value

    def u8(self) -> int:
        if self.pos >= self.end:
            raise CdrError('payload ends inside a field')
        self.pos += 1
        return self.buf[self.pos - 1]

    def u32(self) -> int:
        return self._take('I', 4)

    def i32(self) -> int:
        return self._take('i', 4)

    def f64(self) -> float:
        return self._take('d', 8)

    def string(self) -> str:
        n = self.u32()
        if n == 0 or self.pos + n > self.end:
            raise CdrError('bad string length')
        text = bytes(self.buf[self.pos:self.pos + n - 1]).decode('utf-8', 'replace')
        self.pos += n
        return text

    def f64_array(self) -> list[float]:
        n = self.u32()
        if n == 0:
            return []
        self._align(8)
        if self.pos + 8 * n > self.end:
            raise CdrError('payload ends inside a float64 sequence')
        values = list(struct.unpack_from(f'{self.e}{n}d', self.buf, self.pos))
        self.pos += 8 * n
        return values


def float64(buf, start: int = 0, end: int | None = None) -> float:
    """std_msgs/msg/Float64 -> its ``data``."""
    end = len(buf) if end is None else end
    if end - start >= 12 and buf[start] == 0 and buf[start + 1] == 1:  # the common case
        return struct.unpack_from('<d', buf, start + 4)[0]
    return _Cursor(buf, start, end).f64()


def float64_multiarray(buf, start: int = 0, end: int | None = None) -> tuple[str, list]:
    """std_msgs/msg/Float64MultiArray -> (label, data); label: dim[0]'s, or '' without
    dims; of a table (two dims, rows x fields: /motor_sim/true_state,
    /speed_controller/observed) both, 'rows;<fields>'."""
    c = _Cursor(buf, start, len(buf) if end is None else end)
    labels = []
    for _ in range(c.u32()):
        labels.append(c.string())
        c.u32()  # size
        c.u32()  # stride
    c.u32()      # data_offset
    return ';'.join(labels[:2]), c.f64_array()


def diagnostic_array(buf, start: int = 0, end: int | None = None) -> dict:
    """diagnostic_msgs/msg/DiagnosticArray -> {'stamp': s, 'status': [...]}."""
    c = _Cursor(buf, start, len(buf) if end is None else end)
    sec, nanosec = c.i32(), c.u32()
    frame_id = c.string()
    status = []
    for _ in range(c.u32()):
        level = c.u8()
        name, message, hardware_id = c.string(), c.string(), c.string()
        values = {}
        for _ in range(c.u32()):
            key = c.string()
            values[key] = c.string()
        status.append({'level': level, 'name': name, 'message': message,
                       'hardware_id': hardware_id, 'values': values})
    return {'stamp': sec + nanosec * 1e-9, 'frame_id': frame_id, 'status': status}


FAST_DECODERS = {
    'std_msgs/msg/Float64': float64,
    'std_msgs/msg/Float64MultiArray': float64_multiarray,
    'diagnostic_msgs/msg/DiagnosticArray': diagnostic_array,
}


def generic_decoder(schema_name: str, schema_text: bytes):
    """A decoder for any ros2msg schema (mcap-ros2-support), returning message objects."""
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory

    schema = Schema(id=1, name=schema_name, encoding='ros2msg', data=schema_text)
    return DecoderFactory().decoder_for('cdr', schema)
