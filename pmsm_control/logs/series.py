"""Topics of a log as columns: log times and decoded values, ready for analysis.

``read_log`` reads a whole log (file or bag directory, reader.py) and returns, per
topic, the log times [ns] and the decoded values. Long logs (10 minutes at 1 kHz on
9 topics is 5 M messages) are decoded a chunk at a time through the chunk's message
index (log time and offset of every message of a channel): a Float64 column is one
numpy gather of the 8 bytes after each CDR header, a Float64MultiArray column of a
fixed layout one gather of the trailing float64 block, with no Python work per
message. Chunks without message indexes, odd payloads and other types are decoded
message by message (logs/cdr.py).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pmsm_control.logs import cdr
from pmsm_control.logs.reader import McapFile, log_files

F64 = 'std_msgs/msg/Float64'
ARRAY = 'std_msgs/msg/Float64MultiArray'
_HEAD = 9 + 22          # record header + message fields before the payload


@dataclass
class Series:
    """The messages of one topic: times [ns, log time] and decoded values.

    values: float64 array for Float64; (n, k) array for Float64MultiArray (plus
    ``label``, the layout's dim[0] label; ``rows;<fields>`` for a table, whose rows
    ``table_rows`` gives), or a list of arrays where messages differ in length; a list
    of dicts for DiagnosticArray; a list of decoded objects for anything else.
    """

    topic: str
    type: str
    t_ns: np.ndarray
    values: object
    label: str = ''
    qos: str = ''

    @property
    def count(self) -> int:
        return len(self.t_ns)


@dataclass
class Log:
    path: str
    series: dict[str, Series] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    types: dict[str, str] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    files: list[str] = field(default_factory=list)


def _gather(arr: np.ndarray, starts: np.ndarray, n: int) -> np.ndarray:
    """(len(starts), n) bytes: arr[starts[i]:starts[i]+n] for each i."""
    return arr[starts[:, None] + np.arange(n)]


class _Column:
    """Accumulates one topic: numpy blocks and single messages, in any order."""

    def __init__(self, ch):
        self.type, self.label = ch.type, ''
        self.t_blocks, self.v_blocks, self.t_one, self.v_one = [], [], [], []
        self.decode = cdr.FAST_DECODERS.get(ch.type)
        if self.decode is None:
            gen = cdr.generic_decoder(ch.type, ch.schema.data) \
                if ch.schema and ch.schema.encoding == 'ros2msg' else None
            self.decode = (lambda b, s, e: gen(bytes(b[s:e]))) if gen else \
                (lambda b, s, e: bytes(b[s:e]))

    def one(self, log_time: int, buf, start: int, end: int) -> None:
        value = self.decode(buf, start, end)
        if self.type == ARRAY:
            self.label, value = value
        self.t_one.append(log_time)
        self.v_one.append(value)

    def block(self, data: bytes, index: np.ndarray) -> None:
        """All messages of this channel in one chunk, vectorized where possible."""
        t, off = index[:, 0].astype(np.int64), index[:, 1].astype(np.int64)
        arr = np.frombuffer(data, np.uint8)
        lens = _gather(arr, off + 1, 8).view('<u8').ravel() - 22
        start = off + _HEAD
        if self.type in (F64, ARRAY) and len(off) and (lens == lens[0]).all() \
                and (arr[start] == 0).all() and (arr[start + 1] == 1).all():
            L = int(lens[0])
            if self.type == F64 and L == 12:
                self.t_blocks.append(t)
                self.v_blocks.append(_gather(arr, start + 4, 8).copy().view('<f8').ravel())
                return
            if self.type == ARRAY:
                label, first = cdr.float64_multiarray(data, int(start[0]), int(start[0]) + L)
                k = len(first)
                prefix = L - 8 * k
                head = _gather(arr, start, prefix)
                if k and (head == head[0]).all():   # same layout bytes in every message
                    self.label = label
                    self.t_blocks.append(t)
                    self.v_blocks.append(_gather(arr, start + prefix, 8 * k).copy()
                                         .view('<f8').reshape(len(t), k))
                    return
        for ti, s, n in zip(t.tolist(), start.tolist(), lens.tolist()):
            self.one(ti, data, s, s + n)

    def series(self, topic: str, qos: str) -> Series:
        t = np.concatenate(self.t_blocks + [np.asarray(self.t_one, dtype=np.int64)])
        order = np.argsort(t, kind='stable')
        if self.type == F64:
            v = np.concatenate(self.v_blocks + [np.asarray(self.v_one, dtype=float)])[order]
        elif self.type == ARRAY and len(widths := {b.shape[1] for b in self.v_blocks}
                                        | {len(x) for x in self.v_one}) == 1 and 0 not in widths:
            k = self.v_blocks[0].shape[1] if self.v_blocks else len(self.v_one[0])
            v = np.vstack(self.v_blocks + [np.asarray(self.v_one, dtype=float)
                                           .reshape(-1, k)])[order]
        else:
            rows = [r for b in self.v_blocks for r in b] + self.v_one
            v = [rows[i] for i in order]
        return Series(topic, self.type, t[order], v, self.label, qos)


def table_rows(s: Series, fields: tuple[str, ...]) -> np.ndarray:
    """The rows (n, len(fields)) of a table topic (Float64MultiArray of rows x
    ``fields``, e.g. speed_controller/observed), in log-time order of their messages;
    ValueError if its layout is another."""
    if s.type != ARRAY or s.label != 'rows;' + ','.join(fields):
        raise ValueError(f'{s.topic}: layout {s.label!r}, expected rows of '
                         f'{",".join(fields)}')
    f = len(fields)
    if s.count == 0:
        return np.zeros((0, f))
    flat = np.concatenate([np.asarray(v, dtype=float).ravel() for v in s.values]) \
        if isinstance(s.values, list) else np.asarray(s.values, dtype=float).ravel()
    if len(flat) % f:
        raise ValueError(f'{s.topic}: {len(flat)} values, not whole rows of {f}')
    return flat.reshape(-1, f)


def read_log(path: str | Path, topics=None) -> Log:
    """Read a log; decode the ``topics`` asked for (None: every topic) into Series.

    Every topic is counted; each Series is sorted by log time.
    """
    log = Log(str(path))
    files, notes = log_files(path)
    log.files, log.warnings = [str(f) for f in files], list(notes)
    columns: dict[str, _Column] = {}
    qos: dict[str, str] = {}

    def column(ch):
        topic = ch.topic
        if topic not in log.types:
            log.types[topic] = ch.type
            qos[topic] = ch.metadata.get('offered_qos_profiles', '')
        if topics is not None and topic not in topics:
            return None
        col = columns.get(topic)
        if col is None:
            col = columns[topic] = _Column(ch)
        return col

    for f in files:
        mf = McapFile(f)
        try:
            for item in mf.items(indexed=True):
                if len(item) == 2:                    # a whole indexed chunk
                    data, index = item
                    for cid, idx in index.items():
                        ch = mf.channels[cid]
                        log.counts[ch.topic] = log.counts.get(ch.topic, 0) + len(idx)
                        col = column(ch)
                        if col is not None:
                            try:
                                col.block(data, idx)
                            except cdr.CdrError as exc:
                                log.warnings.append(f'{f}: {ch.topic}: undecodable '
                                                    f'messages skipped ({exc})')
                    continue
                cid, log_time, _pub, _seq, buf, start, end = item
                ch = mf.channels.get(cid)
                if ch is None:
                    continue
                log.counts[ch.topic] = log.counts.get(ch.topic, 0) + 1
                col = column(ch)
                if col is not None:
                    try:
                        col.one(log_time, buf, start, end)
                    except cdr.CdrError as exc:
                        log.warnings.append(f'{f}: {ch.topic}: undecodable message '
                                            f'skipped ({exc})')
        finally:
            log.warnings.extend(mf.warnings)
            mf.close()
    for topic, col in columns.items():
        log.series[topic] = col.series(topic, qos.get(topic, ''))
    return log
