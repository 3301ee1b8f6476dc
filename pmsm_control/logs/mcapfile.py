"""A lean MCAP file writer: chunked, indexed, with summary and statistics.

Why not ``mcap.writer.Writer``: its ``add_message`` costs 15-40 µs on this class of
machine (a dataclass and a record builder per message), which alone is 0.1-0.4 of a
core at 9 topics x 1 kHz; a recorder that falls behind loses messages once its DDS
queues fill. Here a message is one ``struct.pack`` into the open chunk plus an
index entry (about 1-2 µs). The records follow the MCAP specification
(https://mcap.dev/spec) field for field; ``mcap``'s reader, rosbags and @mcap/core
read the files (test_mcap_writer.py).

Layout: magic, Header, then Schema/Channel records at top level as they are
registered (so they precede every chunk that uses them, which keeps a cut file
readable), Chunks each followed by their MessageIndex records, Metadata, DataEnd,
summary (Schemas, Channels, Statistics, ChunkIndexes, MetadataIndexes, SummaryOffsets),
Footer, magic.
"""
from __future__ import annotations

import struct
import zlib

MAGIC = b'\x89MCAP0\r\n'
_OP = {'header': 0x01, 'footer': 0x02, 'schema': 0x03, 'channel': 0x04, 'message': 0x05,
       'chunk': 0x06, 'message_index': 0x07, 'chunk_index': 0x08, 'statistics': 0x0B,
       'metadata': 0x0C, 'metadata_index': 0x0D, 'summary_offset': 0x0E, 'data_end': 0x0F}
_MSG_HEAD = struct.Struct('<BQHIQQ')     # opcode, length, channel, sequence, log, publish
ZSTD_LEVEL = 1                           # libmcap's CompressionLevel::Default for zstd


def _str(s: str) -> bytes:
    b = s.encode()
    return struct.pack('<I', len(b)) + b


def _map(d: dict) -> bytes:
    body = b''.join(_str(k) + _str(v) for k, v in d.items())
    return struct.pack('<I', len(body)) + body


def _record(op: str, body: bytes) -> bytes:
    return struct.pack('<BQ', _OP[op], len(body)) + body


def _compressor(compression: str):
    if compression == 'zstd':
        import zstandard
        return zstandard.ZstdCompressor(level=ZSTD_LEVEL).compress
    if compression == 'lz4':
        import lz4.frame
        return lz4.frame.compress
    if compression in ('', 'none'):
        return None
    raise ValueError(f"compression must be 'zstd', 'lz4' or 'none', got {compression!r}")


class McapFileWriter:
    """Write one MCAP file to an open binary stream (not thread safe)."""

    def __init__(self, stream, *, profile: str, library: str, compression: str = 'zstd',
                 chunk_size: int = 768 * 1024):
        self._out = stream
        self._compress = _compressor(compression)
        self._compression = '' if self._compress is None else compression
        self.chunk_size = chunk_size
        self._pos = 0
        self._schemas: list[bytes] = []
        self._channels: list[bytes] = []
        self._chunk_indexes: list[bytes] = []
        self._metadata_indexes: list[bytes] = []
        self._counts: dict[int, int] = {}
        self.message_count = 0
        self.chunk_count = 0
        self.start_time = None
        self.end_time = 0
        self._reset_chunk()
        self._emit(MAGIC + _record('header', _str(profile) + _str(library)))

    # -- low level -------------------------------------------------------------
    def _emit(self, data: bytes) -> None:
        self._out.write(data)
        self._pos += len(data)

    def tell(self) -> int:
        """Bytes written to the stream so far (the open chunk not included)."""
        return self._pos

    def _reset_chunk(self) -> None:
        self._chunk = bytearray()
        self._index: dict[int, list] = {}
        self._chunk_start = None
        self._chunk_end = 0

    # -- records -----------------------------------------------------------------
    def add_schema(self, schema_id: int, name: str, encoding: str, data: bytes) -> None:
        rec = _record('schema', struct.pack('<H', schema_id) + _str(name) + _str(encoding)
                      + struct.pack('<I', len(data)) + data)
        self._schemas.append(rec)
        self._emit(rec)

    def add_channel(self, channel_id: int, schema_id: int, topic: str, encoding: str,
                    metadata: dict) -> None:
        rec = _record('channel', struct.pack('<HH', channel_id, schema_id) + _str(topic)
                      + _str(encoding) + _map(metadata))
        self._channels.append(rec)
        self._counts.setdefault(channel_id, 0)
        self._emit(rec)

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int = 0) -> None:
        chunk = self._chunk
        idx = self._index.get(channel_id)
        if idx is None:
            idx = self._index[channel_id] = []
        idx.append((log_time, len(chunk)))
        chunk += _MSG_HEAD.pack(0x05, 22 + len(data), channel_id, sequence, log_time,
                                publish_time)
        chunk += data
        if self._chunk_start is None or log_time < self._chunk_start:
            self._chunk_start = log_time
        if log_time > self._chunk_end:
            self._chunk_end = log_time
        self._counts[channel_id] = self._counts.get(channel_id, 0) + 1
        if len(chunk) >= self.chunk_size:
            self.close_chunk()

    def close_chunk(self) -> None:
        """Write the open chunk (if any) and its message indexes."""
        if not self._index:
            return
        raw = bytes(self._chunk)
        data = self._compress(raw) if self._compress else raw
        start, end = self._chunk_start, self._chunk_end
        body = struct.pack('<QQQI', start, end, len(raw), zlib.crc32(raw)) + \
            _str(self._compression) + struct.pack('<Q', len(data)) + data
        chunk_offset = self._pos
        rec = _record('chunk', body)
        index_offsets, index_recs, pos = {}, [], chunk_offset + len(rec)
        for cid, entries in self._index.items():
            arr = b''.join(struct.pack('<QQ', t, o) for t, o in entries)
            irec = _record('message_index', struct.pack('<HI', cid, len(arr)) + arr)
            index_offsets[cid] = pos
            pos += len(irec)
            index_recs.append(irec)
        indexes = b''.join(index_recs)
        self._emit(rec + indexes)
        offsets = b''.join(struct.pack('<HQ', c, o) for c, o in index_offsets.items())
        self._chunk_indexes.append(_record('chunk_index', struct.pack(
            '<QQQQ', start, end, chunk_offset, len(rec)) + struct.pack('<I', len(offsets))
            + offsets + struct.pack('<Q', len(indexes)) + _str(self._compression)
            + struct.pack('<QQ', len(data), len(raw))))
        n = sum(len(e) for e in self._index.values())
        self.message_count += n
        self.chunk_count += 1
        self.start_time = start if self.start_time is None else min(self.start_time, start)
        self.end_time = max(self.end_time, end)
        self._reset_chunk()

    def add_metadata(self, name: str, data: dict) -> None:
        self.close_chunk()
        rec = _record('metadata', _str(name) + _map(data))
        self._metadata_indexes.append(_record('metadata_index', struct.pack(
            '<QQ', self._pos, len(rec)) + _str(name)))
        self._emit(rec)

    def flush(self) -> None:
        """Close the open chunk and hand everything to the OS."""
        self.close_chunk()
        self._out.flush()

    def finish(self) -> None:
        """DataEnd, summary, footer, magic. The stream stays open."""
        self.close_chunk()
        self._emit(_record('data_end', struct.pack('<I', 0)))
        summary_start = self._pos
        groups = []
        counts = b''.join(struct.pack('<HQ', c, n) for c, n in self._counts.items())
        stats = _record('statistics', struct.pack(
            '<QHIIII', self.message_count, len(self._schemas), len(self._channels), 0,
            len(self._metadata_indexes), self.chunk_count) + struct.pack(
            '<QQ', self.start_time or 0, self.end_time) + struct.pack('<I', len(counts))
            + counts)
        summary = bytearray()
        for op, recs in (('schema', self._schemas), ('channel', self._channels),
                         ('statistics', [stats]), ('chunk_index', self._chunk_indexes),
                         ('metadata_index', self._metadata_indexes)):
            if recs:
                blob = b''.join(recs)
                groups.append((op, summary_start + len(summary), len(blob)))
                summary += blob
        offsets_start = summary_start + len(summary)
        for op, start, length in groups:
            summary += _record('summary_offset', struct.pack('<BQQ', _OP[op], start, length))
        footer_head = struct.pack('<BQQQ', _OP['footer'], 20, summary_start, offsets_start)
        crc = zlib.crc32(footer_head, zlib.crc32(bytes(summary)))
        self._emit(bytes(summary) + footer_head + struct.pack('<I', crc) + MAGIC)
        self._out.flush()
