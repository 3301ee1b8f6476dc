"""Helpers shared by the MCAP tests: independent readers and synthetic logs.

Two readers that share no code with pmsm_control.logs: ``rosbags`` (AnyReader,
typestore ROS2_JAZZY; it also checks each channel's RIHS01 type hash) and the npm
``@mcap/core`` indexed reader (test/js/mcap_counts.mjs: summary, chunk and message
indexes, CRCs). test/js/node_modules is installed once with
``npm ci --prefix test/js`` (exact versions from test/js/package-lock.json).
Without Node.js the cross-check fails under ``make test`` and is skipped in a plain
pytest run; the tests call it after their other checks, so those still run.
"""
from __future__ import annotations

import json
import shutil
import struct
import subprocess
from pathlib import Path

from conftest import missing

JS_DIR = Path(__file__).resolve().parent / 'js'
F64_HASH = 'RIHS01_705ba9c3d1a09df43737eb67095534de36fd426c0587779bda2bc51fe790182a'


def node_counts(path: Path) -> dict:
    """Open ``path`` with @mcap/core's indexed reader; its JSON report."""
    node = shutil.which('node')
    if node is None:     # fails under make test; a plain pytest run skips (conftest.missing)
        missing('node (Node.js) is not installed: the @mcap/core cross-check needs it')
    if not (JS_DIR / 'node_modules' / '@mcap' / 'core').is_dir():
        npm = shutil.which('npm')
        assert npm, 'node is installed but npm is not: cannot install test/js (npm ci)'
        subprocess.run([npm, 'ci', '--no-audit', '--no-fund', '--prefix', str(JS_DIR)],
                       check=True, capture_output=True, timeout=300)
    out = subprocess.run([node, str(JS_DIR / 'mcap_counts.mjs'), str(path)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, f'@mcap/core could not open {path}: {out.stderr}'
    return json.loads(out.stdout)


def rosbags_counts(path: Path) -> dict:
    """{topic: count} read by rosbags' AnyReader (first and last message of each
    topic deserialized with the Jazzy typestore; every message counted)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    counts: dict[str, int] = {}
    last = {}
    with AnyReader([Path(path)], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        for conn, _t, raw in r.messages():
            if conn.topic not in counts:
                r.deserialize(raw, conn.msgtype)
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            last[conn.topic] = (conn, raw)
        for conn, raw in last.values():
            r.deserialize(raw, conn.msgtype)
    return counts


def f64(value: float) -> bytes:
    """CDR of std_msgs/Float64 (little endian)."""
    return b'\x00\x01\x00\x00' + struct.pack('<d', value)


def chunk_spans(path: Path) -> list[tuple[int, int]]:
    """(start, end) byte offsets of each Chunk record of an MCAP file."""
    data, pos, spans = Path(path).read_bytes(), 8, []
    while pos + 9 <= len(data):
        op, length = struct.unpack_from('<BQ', data, pos)
        if op == 0x06:
            spans.append((pos, pos + 9 + length))
        pos += 9 + length
    return spans
