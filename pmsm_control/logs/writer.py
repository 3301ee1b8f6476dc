"""MCAP bags in the layout Jazzy's rosbag2 writes (``ros2 bag record -s mcap``).

A bag is a directory ``NAME/`` holding ``NAME_0.mcap``, ``NAME_1.mcap``, ... (a new
file at each split) and ``metadata.yaml``, exactly as rosbag2 lays it out, so that
``ros2 bag info NAME``, ``ros2 bag play NAME``, rosbags, Foxglove and PlotJuggler
open it. Each file has (rosbag2_storage_mcap/src/mcap_storage.cpp):

- header profile ``ros2``;
- one schema per type, encoding ``ros2msg``, the full definition (msgdefs.py);
- one channel per topic, message encoding ``cdr``, channel metadata
  ``offered_qos_profiles`` (the publishers' QoS as rosbag2's YAML) and
  ``topic_type_hash`` (RIHS01);
- messages with log time = receive time, publish time = the publisher's source time;
- chunks compressed with zstd: rosbag2's default (mcap::McapWriterOptions keeps the
  C++ library's Compression::Zstd, level Default = 1), and the ``mcap`` Python
  package already depends on both ``zstandard`` and ``lz4``, so zstd needs nothing
  extra; lz4 (``compression: lz4``) is there for the least CPU per chunk;
- a metadata record ``rosbag2`` with ``serialized_metadata`` (the bag metadata YAML),
  a summary with statistics, chunk indexes and message indexes.

Crash safety: schema and channel records are written (and flushed) at the top level
before any chunk that uses them, and each chunk is one record, so a file cut
anywhere still holds every chunk written before the cut. ``flush()`` closes the current chunk; the recorder calls it at
least every ``chunk_interval`` seconds, bounding what a SIGKILL can lose.
No rclpy here: QoS and type hashes arrive as plain values from the node.
"""
from __future__ import annotations

import datetime
import os
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from pmsm_control.logs.mcapfile import McapFileWriter
from pmsm_control.logs.msgdefs import msg_definition

ROS_DISTRO = 'jazzy'
BAG_VERSION = 9                      # rosbag2 metadata version written by Jazzy
DEFAULT_CHUNK_SIZE = 768 * 1024      # rosbag2 / libmcap default chunk size [bytes]
INFINITE_NS = 2 ** 63 - 1            # RMW_DURATION_INFINITE in nanoseconds

COMPRESSION = ('zstd', 'lz4', 'none')

try:
    from importlib.metadata import version as _version
    LIBRARY = f'pmsm_control {_version("pmsm_control")}'
except Exception:  # noqa: BLE001 - running from a source tree
    LIBRARY = 'pmsm_control'

# rmw_qos_*_policy_to_str() names, indexed by the rmw enum value (rosbag2 qos.cpp, v9).
_HISTORY = ('system_default', 'keep_last', 'keep_all', 'unknown')
_RELIABILITY = ('system_default', 'reliable', 'best_effort', 'unknown', 'best_available')
_DURABILITY = ('system_default', 'transient_local', 'volatile', 'unknown', 'best_available')
_LIVELINESS = ('system_default', 'automatic', 'manual_by_node', 'manual_by_topic', 'unknown',
               'best_available')


def _policy(names: tuple, value) -> str:
    if isinstance(value, str):
        return value
    value = int(value)
    return names[value] if 0 <= value < len(names) else 'unknown'


def _duration(ns: int) -> dict:
    ns = int(ns)
    return {'sec': ns // 1_000_000_000, 'nsec': ns % 1_000_000_000}


def qos_entry(*, history=3, depth=0, reliability=1, durability=2, deadline_ns=INFINITE_NS,
              lifespan_ns=INFINITE_NS, liveliness=1, liveliness_lease_duration_ns=INFINITE_NS,
              avoid_ros_namespace_conventions=False) -> dict:
    """One offered QoS profile as rosbag2 (v9) serializes it.

    Policies are rmw enum values (as rclpy's QoSProfile holds them) or their names;
    durations in nanoseconds. The defaults are what a Fast DDS publisher's discovered
    profile looks like (history is not sent over discovery: unknown, depth 0).
    """
    return {
        'history': _policy(_HISTORY, history),
        'depth': int(depth),
        'reliability': _policy(_RELIABILITY, reliability),
        'durability': _policy(_DURABILITY, durability),
        'deadline': _duration(deadline_ns),
        'lifespan': _duration(lifespan_ns),
        'liveliness': _policy(_LIVELINESS, liveliness),
        'liveliness_lease_duration': _duration(liveliness_lease_duration_ns),
        'avoid_ros_namespace_conventions': bool(avoid_ros_namespace_conventions),
    }


def _dump(data) -> str:
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=False)


def qos_yaml(profiles: list[dict]) -> str:
    """Channel metadata ``offered_qos_profiles``: rosbag2's YAML list of profiles."""
    return _dump(profiles).rstrip('\n') if profiles else ''


@dataclass
class TopicInfo:
    """What the bag needs to know about one topic (from the ROS graph)."""

    name: str
    type: str                         # e.g. std_msgs/msg/Float64
    offered_qos: list = field(default_factory=list)  # qos_entry() dicts, one per publisher
    type_hash: str = ''               # RIHS01_...
    definition: str | None = None     # ros2msg text; looked up from the .msg files if None


@dataclass
class _FileStats:
    path: Path
    start_ns: int | None = None
    end_ns: int = 0
    count: int = 0


class BagWriter:
    """Writes a rosbag2-layout MCAP bag directory, optionally split by size or duration.

    ``bag_dir``: created (must not exist, like ``ros2 bag record -o``).
    ``max_file_size``: bytes, 0 = no limit; checked whenever a chunk is closed.
    ``max_file_duration``: seconds of log time per file, 0 = no limit.
    """

    def __init__(self, bag_dir: str | Path, *, max_file_size: int = 0,
                 max_file_duration: float = 0.0, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 compression: str = 'zstd'):
        if compression not in COMPRESSION:
            raise ValueError(f'compression must be one of {list(COMPRESSION)}, '
                             f'got {compression!r}')
        self.bag_dir = Path(bag_dir)
        self.name = self.bag_dir.name
        self.bag_dir.mkdir(parents=True, exist_ok=False)
        self.max_file_size = int(max_file_size)
        self.max_file_duration_ns = int(max_file_duration * 1e9)
        self.chunk_size = int(chunk_size)
        self.compression = compression
        self.topics: dict[str, TopicInfo] = {}
        self.counts: dict[str, int] = {}
        self.files: list[_FileStats] = []
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._writer: McapFileWriter | None = None
        self._stream = None
        self._split_due = False      # the size is reached: a new file at the next message
        self._open_file()

    # -- files ---------------------------------------------------------------
    def _open_file(self) -> None:
        path = self.bag_dir / f'{self.name}_{len(self.files)}.mcap'
        self._stream = open(path, 'wb')
        self._last_tell = 0
        self._writer = McapFileWriter(self._stream, profile='ros2', library=LIBRARY,
                                      compression=self.compression,
                                      chunk_size=self.chunk_size)
        self._stream.flush()
        self.files.append(_FileStats(path))
        self._schemas.clear()
        self._channels.clear()
        for topic in self.topics.values():
            self._register(topic)

    def _close_file(self) -> None:
        self._writer.add_metadata('rosbag2', {'serialized_metadata': _dump(self.metadata())})
        self._writer.finish()
        self._stream.flush()
        os.fsync(self._stream.fileno())
        self._stream.close()
        self._writer = None

    def _register(self, topic: TopicInfo) -> None:
        if topic.type not in self._schemas:
            text = topic.definition if topic.definition is not None \
                else msg_definition(topic.type)
            self._schemas[topic.type] = len(self._schemas) + 1
            self._writer.add_schema(self._schemas[topic.type], topic.type, 'ros2msg',
                                    text.encode())
        self._channels[topic.name] = len(self._channels) + 1
        self._writer.add_channel(self._channels[topic.name], self._schemas[topic.type],
                                 topic.name, 'cdr',
                                 {'offered_qos_profiles': qos_yaml(topic.offered_qos),
                                  'topic_type_hash': topic.type_hash})
        self._stream.flush()   # schema and channel on disk before any chunk using them

    def split(self) -> None:
        """Close the current file (finished) and continue in the next one; metadata.yaml
        then lists the new file too (as rosbag2's split does), so that a recorder killed
        while writing it leaves a bag whose metadata names every file (recover.py)."""
        self._close_file()
        self._open_file()
        self._split_due = False
        self.write_metadata_yaml()

    # -- writing -------------------------------------------------------------
    def add_topic(self, topic: TopicInfo) -> None:
        """Declare a topic (schema and channel); raises DefinitionNotFound if unknown."""
        if topic.name in self.topics:
            return
        if topic.definition is None:
            topic.definition = msg_definition(topic.type)
        self.topics[topic.name] = topic
        self.counts[topic.name] = 0
        self._register(topic)

    def write(self, topic: str, log_time_ns: int, data: bytes, publish_time_ns: int = 0,
              sequence: int = 0) -> None:
        """Append one serialized (CDR) message of a declared topic."""
        current = self.files[-1]
        if self._split_due or (self.max_file_duration_ns and current.start_ns is not None
                               and log_time_ns - current.start_ns >= self.max_file_duration_ns):
            self.split()
            current = self.files[-1]
        self._writer.add_message(self._channels[topic], log_time_ns, data,
                                 publish_time_ns or log_time_ns, sequence & 0xFFFFFFFF)
        if self._writer.tell() != self._last_tell:   # a chunk was closed (chunk_size)
            self._last_tell = self._writer.tell()
            self._check_size()
        if current.start_ns is None:
            current.start_ns = log_time_ns
        current.start_ns = min(current.start_ns, log_time_ns)
        current.end_ns = max(current.end_ns, log_time_ns)
        current.count += 1
        self.counts[topic] += 1

    def flush(self) -> None:
        """Close the chunk in progress (if any) and hand it to the OS; split by size."""
        self._writer.flush()
        self._last_tell = self._writer.tell()
        self._check_size()

    def _check_size(self) -> None:
        # The next file is opened with the next message, not now: a bag that ends
        # right after the size is reached (a flush, then no message) gets no empty file.
        if self.max_file_size and self._writer.tell() >= self.max_file_size \
                and self.files[-1].count:
            self._split_due = True

    def close(self) -> None:
        """Finish the current file (summary, indexes) and write metadata.yaml."""
        if self._writer is None:
            return
        self._close_file()
        self.write_metadata_yaml()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- metadata ------------------------------------------------------------
    def metadata(self) -> dict:
        """rosbag2 BagMetadata (version 9) of the bag so far."""
        files = [f for f in self.files if f.count or f is self.files[-1]]
        starts = [f.start_ns for f in files if f.start_ns is not None]
        start = min(starts) if starts else 0
        end = max((f.end_ns for f in files), default=0)
        return {
            'version': BAG_VERSION,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': max(0, end - start)},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': sum(self.counts.values()),
            'topics_with_message_count': [
                {'topic_metadata': {'name': t.name, 'type': t.type,
                                    'serialization_format': 'cdr',
                                    'offered_qos_profiles': t.offered_qos,
                                    'type_description_hash': t.type_hash},
                 'message_count': self.counts[t.name]}
                for t in self.topics.values()],
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [f.path.name for f in files],
            'files': [{'path': f.path.name,
                       'starting_time': {'nanoseconds_since_epoch': f.start_ns or 0},
                       'duration': {'nanoseconds': max(0, f.end_ns - (f.start_ns or 0))},
                       'message_count': f.count} for f in files],
            'custom_data': {'recorded_by': LIBRARY,
                            'recorded_at': datetime.datetime.now(
                                datetime.timezone.utc).isoformat(timespec='seconds')},
            'ros_distro': ROS_DISTRO,
        }

    def write_metadata_yaml(self) -> None:
        path = self.bag_dir / 'metadata.yaml'
        tmp = path.with_suffix('.yaml.tmp')
        tmp.write_text(_dump({'rosbag2_bagfile_information': self.metadata()}))
        tmp.replace(path)
