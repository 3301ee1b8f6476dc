"""Recover a recording whose recorder was killed (SIGKILL, power cut, OOM).

An unfinished file has every complete chunk but no summary (no index, no
statistics), which some tools refuse (``ros2 bag info`` needs the summary). Recovery
reads the file up to its last complete chunk (reader.py) and writes a finished copy
with the same schemas, channels (QoS, type hash), messages and times, then moves the
original aside as ``<name>.mcap.unfinished`` and, for a bag directory, writes
``metadata.yaml`` from the files themselves (the recorder writes the final one only
when it finishes; the one of its last split counts nothing after it). A split bag has
one unfinished file, the last; the files split off before it were finished and are
left as they are. A ``.mcap`` file of the directory that the metadata does not list
(a kill between a split and its metadata) is recovered too, after the listed ones.

    mcap_recorder --recover PATH        PATH: a bag directory or one .mcap file
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pmsm_control.config_errors import exit_on_config_error
from pmsm_control.logs.mcapfile import McapFileWriter
from pmsm_control.logs.reader import McapFile, log_files, split_order
from pmsm_control.logs.writer import LIBRARY, BagWriter, TopicInfo, _FileStats


def _needs_recovery(path: Path) -> bool:
    mf = McapFile(path)
    try:
        for _ in mf.messages():
            pass
        return not mf.finished
    finally:
        mf.close()


def recover_file(src: Path, dst: Path) -> tuple[int, list[str]]:
    """Write a finished copy of ``src`` to ``dst``; return (messages, warnings)."""
    mf = McapFile(src)
    out = open(dst, 'wb')
    writer = McapFileWriter(out, profile=mf.profile or 'ros2',
                            library=f'{LIBRARY} (recovered)')
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    count = 0
    try:
        for cid, log_time, pub_time, seq, buf, start, end in mf.messages():
            ch = mf.channels.get(cid)
            if ch is None:
                continue
            if cid not in channel_ids:
                sid = 0
                if ch.schema is not None:
                    if ch.schema.id not in schema_ids:
                        schema_ids[ch.schema.id] = len(schema_ids) + 1
                        writer.add_schema(schema_ids[ch.schema.id], ch.schema.name,
                                          ch.schema.encoding, ch.schema.data)
                    sid = schema_ids[ch.schema.id]
                channel_ids[cid] = len(channel_ids) + 1
                writer.add_channel(channel_ids[cid], sid, ch.topic, ch.message_encoding,
                                   ch.metadata)
            writer.add_message(channel_ids[cid], log_time, bytes(buf[start:end]), pub_time,
                               seq)
            count += 1
        for name, data in mf.metadata.items():
            writer.add_metadata(name, data)
        writer.finish()
    finally:
        out.close()
        mf.close()
    return count, mf.warnings


def _bag_metadata(bag: Path, files: list[Path]) -> None:
    """metadata.yaml for a recovered bag directory, from the files themselves."""
    import yaml

    # BagWriter.metadata() builds the YAML; feed it the state instead of opening a file.
    meta = BagWriter.__new__(BagWriter)
    meta.bag_dir, meta.name, meta.topics, meta.counts, meta.files = bag, bag.name, {}, {}, []
    for f in files:
        mf = McapFile(f)
        stats = _FileStats(f)
        try:
            for cid, log_time, *_ in mf.messages():
                ch = mf.channels.get(cid)
                if ch is None:
                    continue
                if ch.topic not in meta.topics:
                    qos = yaml.safe_load(ch.metadata.get('offered_qos_profiles') or '[]')
                    meta.topics[ch.topic] = TopicInfo(
                        ch.topic, ch.type, qos or [], ch.metadata.get('topic_type_hash', ''),
                        '')
                    meta.counts[ch.topic] = 0
                meta.counts[ch.topic] += 1
                stats.count += 1
                stats.start_ns = log_time if stats.start_ns is None else \
                    min(stats.start_ns, log_time)
                stats.end_ns = max(stats.end_ns, log_time)
        finally:
            mf.close()
        meta.files.append(stats)
    meta.write_metadata_yaml()


def _unlisted(bag: Path, files: list[Path]) -> list[Path]:
    """The bag's .mcap files that ``files`` leaves out, in split order."""
    listed = {f.name for f in files}
    return sorted((f for f in bag.glob('*.mcap') if f.name not in listed), key=split_order)


def recover(path: str | Path) -> list[str]:
    """Recover a bag directory or file in place; return report lines."""
    path = Path(path)
    files, _ = log_files(path)
    lines = []
    if path.is_dir():
        extra = _unlisted(path, files)
        if extra:
            lines.append(f'{path}: not in metadata.yaml: {", ".join(f.name for f in extra)}')
            files = files + extra
    for f in files:
        if not _needs_recovery(f):
            lines.append(f'{f}: finished, left as is')
            continue
        tmp = f.with_name(f.name + '.recovering')
        count, warnings = recover_file(f, tmp)
        aside = f.with_name(f.name + '.unfinished')
        f.replace(aside)
        tmp.replace(f)
        lines.extend(warnings)
        lines.append(f'{f}: recovered {count} messages (original kept as {aside.name})')
    if path.is_dir():
        _bag_metadata(path, files)
        lines.append(f'{path / "metadata.yaml"}: written')
    return lines


@exit_on_config_error
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog='mcap_recorder --recover',
        description='Finish the MCAP files of a recording whose recorder was killed.')
    parser.add_argument('--recover', metavar='PATH', required=True,
                        help='bag directory or .mcap file')
    args = parser.parse_args(argv)
    for line in recover(args.recover):
        print(line)
    return 0


if __name__ == '__main__':
    sys.exit(main())
