"""logs/writer.py, reader.py, recover.py: the rosbag2 layout, read by independent readers."""
from __future__ import annotations

import pytest
import yaml
from mcap_helpers import F64_HASH, chunk_spans, f64, node_counts, rosbags_counts

from pmsm_control.logs import cdr
from pmsm_control.logs.msgdefs import DELIMITER, msg_definition
from pmsm_control.logs.reader import McapFile
from pmsm_control.logs.series import read_log
from pmsm_control.logs.recover import recover
from pmsm_control.logs.writer import BagWriter, TopicInfo, qos_entry, qos_yaml

T0 = 1_700_000_000_000_000_000


def _bag(path, n=1000, per_chunk=100, **kw):
    """A bag with /speed = 0..n-1 at 1 kHz, one chunk per ``per_chunk`` messages."""
    with BagWriter(path, **kw) as w:
        w.add_topic(TopicInfo('/speed', 'std_msgs/msg/Float64',
                              [qos_entry(reliability=1, durability=2)], F64_HASH))
        for k in range(n):
            w.write('/speed', T0 + k * 1_000_000, f64(k))
            if (k + 1) % per_chunk == 0:
                w.flush()
    return w


def test_definition_is_rosbag2s_full_text():
    text = msg_definition('diagnostic_msgs/msg/DiagnosticArray')
    parts = text.split('\n' + DELIMITER)
    # Depth first, dependencies sorted, each once (message_definition_cache.cpp).
    assert [p.split('\n', 1)[0] for p in parts[1:]] == [
        'MSG: diagnostic_msgs/DiagnosticStatus', 'MSG: diagnostic_msgs/KeyValue',
        'MSG: std_msgs/Header', 'MSG: builtin_interfaces/Time']
    assert 'DiagnosticStatus[] status' in parts[0]


@pytest.mark.parametrize('type_name', ['std_msgs/msg/Float64MultiArray',
                                       'diagnostic_msgs/msg/DiagnosticArray'])
def test_definition_is_enough_to_decode(type_name):
    """mcap-ros2-support decodes our CDR from the schema text alone."""
    from rclpy.serialization import serialize_message

    from pmsm_control.nodes import ros_msgs
    if type_name.endswith('MultiArray'):
        msg = ros_msgs.pack_command((7, 0.5, 1.0, -2.0, 1.0))
    else:
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
        msg = DiagnosticArray(status=[DiagnosticStatus(
            level=b'\x01', name='n', message='m', values=[KeyValue(key='k', value='v')])])
    data = serialize_message(msg)
    decoded = cdr.generic_decoder(type_name, msg_definition(type_name).encode())(data)
    fast = cdr.FAST_DECODERS[type_name](data)
    if type_name.endswith('MultiArray'):
        assert list(decoded.data) == fast[1] == [7, 0.5, 1.0, -2.0, 1.0]
        assert decoded.layout.dim[0].label == fast[0] == 'seq,stamp,u_d,u_q,enable'
    else:
        assert decoded.status[0].values[0].value == fast['status'][0]['values']['k'] == 'v'
        assert fast['status'][0]['level'] == 1


def test_unknown_type_is_refused():
    from pmsm_control.logs.msgdefs import DefinitionNotFound
    with pytest.raises(DefinitionNotFound, match='no_such_pkg'):
        msg_definition('no_such_pkg/msg/Nothing')


def test_qos_yaml_is_rosbag2s():
    text = qos_yaml([qos_entry(history=3, depth=0, reliability=1, durability=2)])
    assert text.splitlines()[:5] == ['- history: unknown', '  depth: 0',
                                     '  reliability: reliable', '  durability: volatile',
                                     '  deadline:']
    assert '    sec: 9223372036\n    nsec: 854775807' in text


def test_bag_layout_and_independent_readers(tmp_path):
    w = _bag(tmp_path / 'run', n=1000)
    path = tmp_path / 'run' / 'run_0.mcap'
    assert sorted(p.name for p in (tmp_path / 'run').iterdir()) == ['metadata.yaml',
                                                                    'run_0.mcap']
    js = node_counts(path)
    assert js['profile'] == 'ros2' and js['metadata'] == ['rosbag2']
    ch = js['channels']['/speed']
    assert (ch['count'], ch['statisticsCount']) == (1000, 1000)
    assert (ch['schema'], ch['schemaEncoding'], ch['messageEncoding']) == \
        ('std_msgs/msg/Float64', 'ros2msg', 'cdr')
    assert ch['metadataKeys'] == ['offered_qos_profiles', 'topic_type_hash']
    assert js['chunks'] == 10
    # rosbags: the bag directory (metadata.yaml) and the file alone; it checks the hash.
    assert rosbags_counts(tmp_path / 'run') == rosbags_counts(path) == {'/speed': 1000}
    # The mcap package's own reader: summary (seeking) and a linear stream.
    from mcap.reader import make_reader
    with open(path, 'rb') as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary.statistics.message_count == 1000 and len(summary.chunk_indexes) == 10
        assert sum(1 for _ in reader.iter_messages()) == 1000
    mf = McapFile(path)
    assert len(list(mf.messages())) == 1000 and mf.finished and not mf.warnings
    meta = yaml.safe_load(mf.metadata['rosbag2']['serialized_metadata'])
    mf.close()
    assert meta['version'] == 9 and meta['storage_identifier'] == 'mcap'
    assert meta['topics_with_message_count'][0]['message_count'] == 1000
    assert meta['topics_with_message_count'][0]['topic_metadata']['type_description_hash'] \
        == F64_HASH
    info = yaml.safe_load((tmp_path / 'run' / 'metadata.yaml').read_text())
    assert info['rosbag2_bagfile_information'] == w.metadata() | {
        'custom_data': info['rosbag2_bagfile_information']['custom_data']}
    log = read_log(tmp_path / 'run')
    assert log.series['/speed'].values.tolist() == [float(k) for k in range(1000)]


def test_split_by_duration_and_size(tmp_path):
    _bag(tmp_path / 'dur', n=2500, max_file_duration=1.0)
    files = sorted((tmp_path / 'dur').glob('*.mcap'))
    assert [f.name for f in files] == ['dur_0.mcap', 'dur_1.mcap', 'dur_2.mcap']
    assert node_counts(files[1])['channels']['/speed']['count'] == 1000
    assert [read_log(f).counts['/speed'] for f in files] == [1000, 1000, 500]
    assert rosbags_counts(tmp_path / 'dur') == {'/speed': 2500}
    assert read_log(tmp_path / 'dur').series['/speed'].values[-1] == 2499

    _bag(tmp_path / 'size', n=3000, max_file_size=8000)
    files = sorted((tmp_path / 'size').glob('*.mcap'))
    # Split once a file reached the size, at a chunk boundary (the summary comes on top).
    assert len(files) >= 2 and all(f.stat().st_size >= 8000 for f in files[:-1])
    assert rosbags_counts(tmp_path / 'size') == {'/speed': 3000}
    assert node_counts(files[-1])['profile'] == 'ros2'
    meta = yaml.safe_load((tmp_path / 'size' / 'metadata.yaml').read_text())
    assert len(meta['rosbag2_bagfile_information']['relative_file_paths']) == len(files)


@pytest.mark.parametrize('cut', ['mid_chunk', 'summary'])
def test_truncated_file_reads_complete_chunks_and_recovers(tmp_path, cut):
    _bag(tmp_path / 'run', n=1000, per_chunk=100)
    path = tmp_path / 'run' / 'run_0.mcap'
    ends = [end for _start, end in chunk_spans(path)]
    data = path.read_bytes()
    # Mid chunk: cut inside the 5th chunk (4 complete). Summary: cut the footer off.
    cut_at = (ends[3] + ends[4]) // 2 if cut == 'mid_chunk' else len(data) - 20
    path.write_bytes(data[:cut_at])
    (tmp_path / 'run' / 'metadata.yaml').unlink()   # the recorder had no time to write it
    expected = 400 if cut == 'mid_chunk' else 1000
    log = read_log(path)
    assert log.counts == {'/speed': expected}
    assert log.series['/speed'].values.tolist() == [float(k) for k in range(expected)]
    assert len(log.warnings) == 1 and ('truncated' in log.warnings[0] or
                                       'summary' in log.warnings[0])
    lines = recover(tmp_path / 'run')
    assert any('recovered' in line for line in lines)
    assert (tmp_path / 'run' / 'run_0.mcap.unfinished').exists()
    assert node_counts(path)['channels']['/speed']['count'] == expected
    assert rosbags_counts(tmp_path / 'run') == {'/speed': expected}
    assert not read_log(tmp_path / 'run').warnings
    # Idempotent: a second run finds nothing to do.
    assert all('left as is' in line or 'metadata.yaml' in line
               for line in recover(tmp_path / 'run'))


def test_existing_bag_is_not_overwritten(tmp_path):
    (tmp_path / 'run').mkdir()
    with pytest.raises(FileExistsError):
        BagWriter(tmp_path / 'run')


@pytest.mark.parametrize('metadata', ['of_the_last_split', 'one_split_behind'])
def test_split_bag_cut_while_writing_its_last_file_recovers_every_file(tmp_path, metadata):
    """A recorder killed while writing the last file of a split bag: the metadata.yaml
    on disk is the one written at the last split (it lists the new file), or, killed
    between a split and that write, one split behind (it does not). Either way every
    file is read and recovered, in split order past NAME_9, nothing lost at a split."""
    bag = tmp_path / 'run'
    w = BagWriter(bag, max_file_size=3000)     # two or three chunks of 50 per file
    w.add_topic(TopicInfo('/speed', 'std_msgs/msg/Float64',
                          [qos_entry(reliability=1, durability=2)], F64_HASH))
    n = 0
    while len(w.files) < 12:                 # 11 files split off, the 12th being written
        w.write('/speed', T0 + n * 1_000_000, f64(n))
        n += 1
        if n % 50 == 0:
            w.flush()
    for _ in range(50):                      # one chunk in the last file ...
        w.write('/speed', T0 + n * 1_000_000, f64(n))
        n += 1
    w.flush()
    for _ in range(20):                      # ... and the start of one more
        w.write('/speed', T0 + n * 1_000_000, f64(n))
        n += 1
    assert len(w.files) == 12
    at_split = (bag / 'metadata.yaml').read_text()
    w.close()
    files = [bag / f'run_{i}.mcap' for i in range(12)]
    assert sorted(bag.glob('*.mcap')) == sorted(files)
    last = files[-1]
    start, end = chunk_spans(last)[-1]       # cut inside the chunk of the last 20: it
    last.write_bytes(last.read_bytes()[:(start + end) // 2])   # and the summary are gone
    info = yaml.safe_load(at_split)
    meta = info['rosbag2_bagfile_information']
    assert meta['relative_file_paths'] == [f.name for f in files]
    if metadata == 'one_split_behind':
        meta['relative_file_paths'].pop()
        meta['files'].pop()
    (bag / 'metadata.yaml').write_text(yaml.safe_dump(info))
    kept = n - 20                            # the messages of complete chunks
    lines = recover(bag)
    assert [ln for ln in lines if 'left as is' in ln] == \
        [f'{f}: finished, left as is' for f in files[:-1]]
    assert any(ln.startswith(f'{last}: recovered') for ln in lines), lines
    assert (metadata == 'one_split_behind') == any('not in metadata.yaml: run_11.mcap' in ln
                                                   for ln in lines)
    assert sorted(p.name for p in bag.glob('*.unfinished')) == ['run_11.mcap.unfinished']
    got = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert got['relative_file_paths'] == [f.name for f in files]
    assert got['message_count'] == kept
    log = read_log(bag)
    assert not log.warnings
    assert log.series['/speed'].values.tolist() == [float(k) for k in range(kept)]
    assert rosbags_counts(bag) == {'/speed': kept}
    assert sum(node_counts(f)['channels']['/speed']['count'] for f in files) == kept


def test_a_bag_that_ends_at_its_size_limit_has_no_empty_last_file(tmp_path):
    """The size is reached at a flush and no message follows: the next file is opened
    only with the next message, so none is left empty (seen in the recorder when its
    last chunk filled the file just before SIGTERM)."""
    from pmsm_control.logs.reader import McapFile
    from pmsm_control.logs.writer import BagWriter, TopicInfo, qos_entry
    bag = BagWriter(tmp_path / 'b', max_file_size=2000, compression='none')
    bag.add_topic(TopicInfo('/x', 'std_msgs/msg/Float64', [qos_entry()], ''))
    for k in range(200):
        bag.write('/x', 1_000 + k, bytes(12))
    bag.flush()                                     # past 2000 bytes: a split is due
    bag.close()
    files = sorted((tmp_path / 'b').glob('*.mcap'))
    counts = []
    for f in files:
        mf = McapFile(f)
        counts.append(sum(1 for _ in mf.messages()))
        mf.close()
    assert len(files) == 1 and counts == [200], counts
    bag2 = BagWriter(tmp_path / 'c', max_file_size=2000, compression='none')
    bag2.add_topic(TopicInfo('/x', 'std_msgs/msg/Float64', [qos_entry()], ''))
    for k in range(200):
        bag2.write('/x', 1_000 + k, bytes(12))
    bag2.flush()
    bag2.write('/x', 5_000, bytes(12))              # the next message opens the next file
    bag2.close()
    assert len(list((tmp_path / 'c').glob('*.mcap'))) == 2
