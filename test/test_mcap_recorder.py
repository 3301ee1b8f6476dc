"""The installed mcap_recorder in its own process, against a 1 kHz publisher process.

Each test checks with our reader and rosbags first and with @mcap/core
(mcap_helpers.node_counts) last, so that a plain pytest run without Node.js still
runs the rest before it skips.
"""
from __future__ import annotations

import json
import signal
import subprocess
from pathlib import Path

import pytest
import yaml
from conftest import wait_for
from mcap_helpers import node_counts, rosbags_counts

from pmsm_control.logs.reader import McapFile
from pmsm_control.logs.series import read_log

PUBLISHER = Path(__file__).resolve().parent / 'mcap_publisher.py'
DEFAULT_TOPICS = ['/speed', '/d1_hat', '/iq', '/speed_ref', '/id', '/drive/state',
                  '/drive/command', '/diagnostics', '/load_torque']


def publish(env, python_exe, count, rate=1000.0, topics='all', wait=True, depth=1000):
    """Run the test publisher; return its per-topic published counts (or the Popen).

    depth: the publishers' reliable keep-last depth. 1000 lets DDS repair what a
    starved scheduler delays, so a count mismatch is the recorder's own loss (the
    benchmark measures the production QoS, keep-last 1 on the loop topics).
    """
    proc = subprocess.Popen([python_exe, str(PUBLISHER), '--count', str(count), '--rate',
                             str(rate), '--topics', topics, '--depth', str(depth)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if not wait:
        return proc
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    return json.loads(out.strip().splitlines()[-1])


def bag_files(bag: Path) -> list[Path]:
    """The .mcap files of a bag directory in split order (name_0, name_1, ..., name_10)."""
    return sorted(bag.glob('*.mcap'), key=lambda p: int(p.stem.rsplit('_', 1)[1]))


def recorder(spawn, bag: Path, *params: str):
    args = ['--ros-args', '-p', f'output:={bag}']
    for p in params:
        args += ['-p', p]
    return spawn('mcap_recorder', *args)


def test_every_message_at_1khz_is_recorded_and_sigint_finishes(spawn, ros_env, python_exe,
                                                               tmp_path):
    bag = tmp_path / 'run'
    rec = recorder(spawn, bag)
    published = publish(ros_env, python_exe, count=5000)   # 5 s at 1 kHz, 9 topics
    assert rec.stop() == 0, rec.output()
    assert sorted(published) == sorted(DEFAULT_TOPICS)
    path = bag / 'run_0.mcap'
    assert rosbags_counts(bag) == published
    log = read_log(bag)
    assert not log.warnings
    assert log.series['/speed'].values.tolist() == [float(k) for k in range(5000)]
    state = log.series['/drive/state']
    assert state.label.startswith('seq,stamp,omega') and state.values[-1][0] == 4999
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['message_count'] == sum(published.values())
    tm = {t['topic_metadata']['name']: t['topic_metadata']
          for t in meta['topics_with_message_count']}
    assert tm['/speed']['type_description_hash'].startswith('RIHS01_')
    assert tm['/drive/state']['offered_qos_profiles'][0]['reliability'] == 'reliable'
    js = node_counts(path)
    assert {t: c['count'] for t, c in js['channels'].items()} == published
    assert {t: c['statisticsCount'] for t, c in js['channels'].items()} == published


def test_sigterm_finishes_and_size_split(spawn, ros_env, python_exe, tmp_path):
    """Split by size: every file finished and readable alone, each message in exactly
    one file, in order across the splits (nothing lost or doubled at a boundary), and
    metadata.yaml lists the files in split order with their counts."""
    bag = tmp_path / 'split'
    rec = recorder(spawn, bag, 'max_bag_size:=20000', 'chunk_interval:=0.1',
                   'topics:=[/speed, /iq]')
    published = publish(ros_env, python_exe, count=2000, topics='/speed,/iq')
    assert rec.stop(signal.SIGTERM) == 0, rec.output()
    files = bag_files(bag)
    assert len(files) >= 3, [f.stat().st_size for f in files]
    per_file = []
    for f in files:
        mf = McapFile(f)
        per_file.append([mf.channels[cid].topic for cid, *_ in mf.messages()])
        mf.close()
        assert mf.finished and not mf.warnings, f
    assert all(per_file), 'an empty split file'
    assert sum(len(t) for t in per_file) == sum(published.values())
    log = read_log(bag)
    assert not log.warnings
    assert log.series['/speed'].values.tolist() == [float(k) for k in range(2000)]
    assert log.series['/iq'].values.tolist() == [float(k) for k in range(2000)]
    assert rosbags_counts(bag) == published
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['relative_file_paths'] == [f.name for f in files]
    assert [fi['message_count'] for fi in meta['files']] == [len(t) for t in per_file]
    js = [node_counts(f)['channels'] for f in files]
    assert [sum(c['count'] for c in ch.values()) for ch in js] == [len(t) for t in per_file]


def test_sigkill_leaves_recoverable_chunks(spawn, ros_env, python_exe, tmp_path):
    bag = tmp_path / 'killed'
    rec = recorder(spawn, bag, 'chunk_interval:=0.1', 'topics:=[/speed, /speed_ref]')
    pub = publish(ros_env, python_exe, count=4000, topics='/speed,/speed_ref', wait=False)
    path = bag / 'killed_0.mcap'
    # Killed while recording, once at least a few chunks are on disk.
    wait_for(lambda: path.exists() and path.stat().st_size > 20000, 60, what='chunks on disk')
    rec.kill9()
    pub.kill()
    pub.wait(10)
    assert not (bag / 'metadata.yaml').exists()
    log = read_log(bag)
    n = log.counts['/speed']
    assert n > 0 and any('truncated' in w for w in log.warnings), log.warnings
    assert log.series['/speed'].values.tolist() == [float(k) for k in range(n)]
    # The way back to a finished bag: mcap_recorder --recover (no ROS needed).
    out = subprocess.run([str(rec.popen.args[0]), '--recover', str(bag)], env=ros_env,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert rosbags_counts(bag)['/speed'] == n
    assert not read_log(bag).warnings
    assert node_counts(path)['channels']['/speed']['count'] == n


def test_sigkill_during_a_split_recording_recovers_every_file(spawn, ros_env, python_exe,
                                                              tmp_path):
    """Killed after several size splits: the files split off before are finished and
    left as they are, the one being written is recovered up to its last chunk, and the
    bag reads back as one log, in split order, with nothing lost at the splits."""
    bag = tmp_path / 'multi'
    rec = recorder(spawn, bag, 'max_bag_size:=12000', 'chunk_interval:=0.05',
                   'topics:=[/speed]')
    pub = publish(ros_env, python_exe, count=20000, topics='/speed', wait=False)
    try:
        wait_for(lambda: len(list(bag.glob('*.mcap'))) >= 4, 120, what='four split files')
        rec.kill9()
    finally:
        pub.kill()
        pub.wait(10)
    files = bag_files(bag)
    before = read_log(bag)
    n = before.counts['/speed']
    assert before.series['/speed'].values.tolist() == [float(k) for k in range(n)]
    out = subprocess.run([str(rec.popen.args[0]), '--recover', str(bag)], env=ros_env,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    left = [f for f in files if f'{f}: finished, left as is' in lines]
    fixed = [f for f in files if any(ln.startswith(f'{f}: recovered') for ln in lines)]
    assert len(left) >= 3 and fixed and sorted(left + fixed) == sorted(files), lines
    assert all(f.with_name(f.name + '.unfinished').exists() for f in fixed)
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['relative_file_paths'] == [f.name for f in files]
    assert meta['message_count'] == n
    log = read_log(bag)
    assert not log.warnings
    assert log.series['/speed'].values.tolist() == [float(k) for k in range(n)]
    assert rosbags_counts(bag) == {'/speed': n}
    assert sum(node_counts(f)['channels'].get('/speed', {'count': 0})['count']
               for f in files) == n


@pytest.mark.parametrize('param, message', [
    ('compression:=gzip', 'compression: must be one of'),
    ('chunk_interval:=0.0', 'chunk_interval: must be > 0'),
    ('max_bag_duration:=-1', 'max_bag_duration: must be >= 0'),
])
def test_bad_parameter_is_one_error_line(spawn, tmp_path, param, message):
    rec = recorder(spawn, tmp_path / 'bad', param)
    rec.popen.wait(60)
    assert rec.popen.returncode == 2
    errors = [line for line in rec.output().splitlines() if line.startswith('error:')]
    assert len(errors) == 1 and message in errors[0], rec.output()


def test_existing_output_is_refused(spawn, tmp_path):
    (tmp_path / 'exists').mkdir()
    rec = recorder(spawn, tmp_path / 'exists')
    rec.popen.wait(60)
    assert rec.popen.returncode == 2
    assert 'error: output:' in rec.output() and 'exists already' in rec.output()


def test_rosbags_sees_the_recorded_qos(spawn, ros_env, python_exe, tmp_path):
    """The channel metadata carries the publisher's offer, as rosbag2 records it."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    bag = tmp_path / 'qos'
    rec = recorder(spawn, bag, 'topics:=[/drive/command]')
    publish(ros_env, python_exe, count=50, topics='/drive/command')
    assert rec.stop() == 0
    with AnyReader([bag / 'qos_0.mcap'],
                   default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        (conn,) = r.connections
        qos = conn.ext.offered_qos_profiles[0]
        assert qos.reliability.name == 'RELIABLE' and qos.durability.name == 'VOLATILE'
        assert conn.msgcount == 50
