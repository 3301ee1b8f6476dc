"""Read ROS 2 MCAP logs: ours, ``ros2 bag record``'s, or any writer of the ros2 profile.

A *log* is one ``.mcap`` file or a rosbag2 bag directory (``metadata.yaml`` and
``NAME_0.mcap``, ``NAME_1.mcap``, ... read in order as one log).

The reader walks the data section record by record (MCAP spec: opcode u8, length
u64, body) instead of trusting the summary at the end, for two reasons: a file whose
writer was killed has no summary, and a linear walk over the chunks is the fastest
way through a long log anyway. A record whose length runs past the end of the file
is where a killed writer stopped: everything before it (every complete chunk) is
returned and ``warnings`` says the file was truncated. A chunk whose CRC does not
match ends the walk the same way. Bad input (missing file, not MCAP) raises
``ConfigError`` naming the file.
"""
from __future__ import annotations

import mmap
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from pmsm_control.config_errors import ConfigError

MAGIC = b'\x89MCAP0\r\n'
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 1, 2, 3, 4, 5, 6
OP_MESSAGE_INDEX, OP_METADATA, OP_DATA_END = 0x07, 0x0C, 0x0F

_U16, _U32, _U64 = struct.Struct('<H'), struct.Struct('<I'), struct.Struct('<Q')
_REC = struct.Struct('<BQ')
_MSG = struct.Struct('<HIQQ')           # channel id, sequence, log time, publish time
_CHUNK = struct.Struct('<QQQI')         # start, end, uncompressed size, uncompressed crc


@dataclass
class Schema:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass
class Channel:
    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict
    schema: Schema | None = None

    @property
    def type(self) -> str:
        return self.schema.name if self.schema else ''


def _string(buf, pos: int) -> tuple[str, int]:
    n = _U32.unpack_from(buf, pos)[0]
    pos += 4
    return bytes(buf[pos:pos + n]).decode('utf-8', 'replace'), pos + n


def _map(buf, pos: int) -> tuple[dict, int]:
    n = _U32.unpack_from(buf, pos)[0]
    pos += 4
    end, out = pos + n, {}
    while pos < end:
        key, pos = _string(buf, pos)
        out[key], pos = _string(buf, pos)
    return out, end


def _decompress(compression: str, data, size: int) -> bytes:
    if compression == '':
        return bytes(data)
    if compression == 'zstd':
        import zstandard
        return zstandard.ZstdDecompressor().decompress(bytes(data), max_output_size=size)
    if compression == 'lz4':
        import lz4.frame
        return lz4.frame.decompress(bytes(data))
    raise ValueError(f'unsupported chunk compression {compression!r}')


class McapFile:
    """One MCAP file, walked linearly. Iterate ``messages()`` once."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        try:
            self._fh = open(self.path, 'rb')
        except FileNotFoundError:
            raise ConfigError(str(path), 'no such file') from None
        except IsADirectoryError:
            raise ConfigError(str(path), 'is a directory, expected an .mcap file') from None
        except OSError as exc:
            raise ConfigError(str(path), f'cannot read ({exc.strerror})') from None
        size = self.path.stat().st_size
        if size < len(MAGIC) or self._fh.read(len(MAGIC)) != MAGIC:
            self._fh.close()
            raise ConfigError(str(path), 'not an MCAP file (no MCAP magic at the start)')
        self._buf = mmap.mmap(self._fh.fileno(), 0, access=mmap.ACCESS_READ)
        self.size = size
        self.profile = self.library = ''
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.metadata: dict[str, dict] = {}
        self.finished = False        # data end + footer + magic seen
        self.truncated_at: int | None = None
        self.chunks = 0
        self.messages_read = 0
        self.warnings: list[str] = []

    def close(self) -> None:
        self._buf.close()
        self._fh.close()

    # -- records -------------------------------------------------------------
    def _schema(self, buf, pos: int, end: int) -> None:
        sid = _U16.unpack_from(buf, pos)[0]
        name, pos = _string(buf, pos + 2)
        encoding, pos = _string(buf, pos)
        n = _U32.unpack_from(buf, pos)[0]
        self.schemas[sid] = Schema(sid, name, encoding, bytes(buf[pos + 4:pos + 4 + n]))
        for ch in self.channels.values():
            if ch.schema_id == sid:
                ch.schema = self.schemas[sid]

    def _channel(self, buf, pos: int, end: int) -> None:
        cid, sid = struct.unpack_from('<HH', buf, pos)
        topic, pos = _string(buf, pos + 4)
        encoding, pos = _string(buf, pos)
        meta, _ = _map(buf, pos)
        self.channels[cid] = Channel(cid, sid, topic, encoding, meta, self.schemas.get(sid))

    def _truncated(self, pos: int, why: str) -> None:
        self.truncated_at = pos
        self.warnings.append(
            f'{self.path}: truncated ({why} at byte {pos} of {self.size}); read up to the '
            f'last complete chunk ({self.chunks} chunks, {self.messages_read} messages); '
            'the rest is lost (the recorder was probably killed: see docs/mcap.md, '
            '"Recovering")')

    def messages(self) -> Iterator[tuple[int, int, int, int, object, int, int]]:
        """Yield (channel_id, log_time, publish_time, sequence, buf, start, end).

        ``buf[start:end]`` is the serialized message; ``buf`` is only valid until the
        next item (copy with ``bytes(buf[start:end])`` to keep it). File order.
        """
        for item in self.items(indexed=False):
            yield item

    def items(self, indexed: bool = True):
        """Messages as in ``messages()``; with ``indexed``, a chunk followed by message
        index records whose channels are all known comes as one item
        ``(data, {channel_id: (n, 2) uint64 array of (log_time, offset)})`` instead,
        so that callers can decode whole columns at once (logs/analyze on long logs).
        """
        buf, size, pos = self._buf, self.size, len(MAGIC)
        pending = None          # (decompressed chunk, {cid: index array})
        while True:
            if pos + 9 > size:
                op = None
            else:
                op, length = _REC.unpack_from(buf, pos)
                body, nxt = pos + 9, pos + 9 + length
                if nxt > size:
                    op = -1
            if pending is not None and op != OP_MESSAGE_INDEX:
                data, index = pending
                pending = None
                if indexed and index and all(c in self.channels for c in index):
                    self.messages_read += sum(len(v) for v in index.values())
                    yield data, index
                else:
                    yield from self._walk_chunk(data)
            if op is None:
                if pos < size or not self.finished:
                    self._truncated(pos, 'file ends inside a record header')
                return
            if op == -1:
                self._truncated(pos, f'file ends inside a record (opcode '
                                f'0x{buf[pos]:02x})')
                return
            if op == OP_CHUNK:
                data = self._chunk(buf, body)
                if data is None:
                    self._truncated(pos, 'corrupt chunk (CRC or decompression failed)')
                    return
                self.chunks += 1
                pending = (data, {})
            elif op == OP_MESSAGE_INDEX:
                if pending is not None:
                    cid, n = struct.unpack_from('<HI', buf, body)
                    pending[1][cid] = np.frombuffer(buf, dtype='<u8', count=n // 8,
                                                    offset=body + 6).reshape(-1, 2).copy()
            elif op == OP_MESSAGE:
                cid, seq, log_time, pub_time = _MSG.unpack_from(buf, body)
                self.messages_read += 1
                yield cid, log_time, pub_time, seq, buf, body + 22, nxt
            elif op == OP_SCHEMA:
                self._schema(buf, body, nxt)
            elif op == OP_CHANNEL:
                self._channel(buf, body, nxt)
            elif op == OP_HEADER:
                self.profile, p = _string(buf, body)
                self.library, _ = _string(buf, p)
            elif op == OP_METADATA:
                name, p = _string(buf, body)
                self.metadata[name], _ = _map(buf, p)
            elif op == OP_DATA_END:
                # The summary follows; its records repeat what the data section had.
                footer = size - len(MAGIC) - 29
                self.finished = footer >= nxt and buf[footer] == OP_FOOTER and \
                    bytes(buf[size - len(MAGIC):]) == MAGIC
                if not self.finished:
                    self.truncated_at = nxt
                    self.warnings.append(
                        f'{self.path}: the summary after byte {nxt} is incomplete; every '
                        f'chunk of the data section was read ({self.chunks} chunks, '
                        f'{self.messages_read} messages)')
                return
            pos = nxt

    def _chunk(self, buf, body: int) -> bytes | None:
        """The decompressed records of one chunk; None if corrupt."""
        _start, _end, usize, crc = _CHUNK.unpack_from(buf, body)
        compression, p = _string(buf, body + 28)
        n = _U64.unpack_from(buf, p)[0]
        try:
            data = _decompress(compression, buf[p + 8:p + 8 + n], usize)
        except ValueError:
            raise
        except Exception:  # noqa: BLE001 - a damaged compressed stream
            return None
        if len(data) != usize or (crc and zlib.crc32(data) != crc):
            return None
        return data

    def _walk_chunk(self, data: bytes) -> list:
        """Every message of a decompressed chunk (schemas/channels in it registered)."""
        out, pos, size = [], 0, len(data)
        unpack_rec, unpack_msg = _REC.unpack_from, _MSG.unpack_from
        while pos + 9 <= size:
            op, length = unpack_rec(data, pos)
            body_, nxt = pos + 9, pos + 9 + length
            if op == OP_MESSAGE:
                cid, seq, log_time, pub_time = unpack_msg(data, body_)
                out.append((cid, log_time, pub_time, seq, data, body_ + 22, nxt))
            elif op == OP_SCHEMA:
                self._schema(data, body_, nxt)
            elif op == OP_CHANNEL:
                self._channel(data, body_, nxt)
            pos = nxt
        self.messages_read += len(out)
        return out


# -- logs (files and bag directories) ------------------------------------------
def split_order(p: Path) -> tuple[int, str]:
    """Sort key of a bag's files: NAME_0, NAME_1, ..., NAME_10 (by the split number)."""
    stem = p.stem.rsplit('_', 1)
    return (int(stem[1]) if len(stem) == 2 and stem[1].isdigit() else -1, p.name)


def log_files(path: str | Path) -> tuple[list[Path], list[str]]:
    """The .mcap files of a log (a file, or a bag directory in rosbag2 order)."""
    path = Path(path)
    if not path.exists():
        raise ConfigError(str(path), 'no such file or directory')
    if not path.is_dir():
        return [path], []
    meta = path / 'metadata.yaml'
    if meta.is_file():
        import yaml
        try:
            info = yaml.safe_load(meta.read_text())['rosbag2_bagfile_information']
            files = [path / Path(p).name for p in info['relative_file_paths']]
        except Exception:  # noqa: BLE001
            raise ConfigError(str(meta), 'not a rosbag2 metadata file') from None
        if info.get('storage_identifier') != 'mcap':
            raise ConfigError(str(meta), f"storage {info.get('storage_identifier')!r} is "
                              'not MCAP (only MCAP bags are read)')
        present = [f for f in files if f.exists()]
        missing = [f.name for f in files if not f.exists()]
        if not present:
            raise ConfigError(str(path), f'bag files missing: {", ".join(missing)}')
        return present, [f'{path}: missing bag files {missing}'] if missing else []

    files = sorted(path.glob('*.mcap'), key=split_order)
    if not files:
        raise ConfigError(str(path), 'directory holds no .mcap file')
    return files, [f'{path}: no metadata.yaml (the recorder did not finish); reading '
                   f'{len(files)} .mcap file(s) in name order']


def iter_raw(path: str | Path, warnings: list | None = None) -> Iterator[tuple[Channel, int, int, int, object, int, int]]:
    """All messages of a log, file after file, with their Channel (file order)."""
    files, notes = log_files(path)
    if warnings is not None:
        warnings.extend(notes)
    for f in files:
        mf = McapFile(f)
        try:
            for cid, log_time, pub_time, seq, buf, start, end in mf.messages():
                ch = mf.channels.get(cid)
                if ch is not None:
                    yield ch, log_time, pub_time, seq, buf, start, end
        finally:
            if warnings is not None:
                warnings.extend(mf.warnings)
            mf.close()
