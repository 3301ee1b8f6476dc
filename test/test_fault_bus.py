"""fault_bus: the soak's misbehaving bus server, with real python-can-remote clients.

Two clients play the inverter (feedback frames) and the bridge (command frames); the
test sets each fault on the control port and reads what the other client receives.
"""
from __future__ import annotations

import os
import secrets
import socket
import subprocess
import sys
import time
from multiprocessing.connection import Client

import pytest

from pmsm_control.drive_can.bus import BUS_OFF_FLAG, close_bus, open_bus, to_message
from pmsm_control.drive_can.protocol import DriveProtocol
from pmsm_control.soak.fault_bus import KEY_ENV

PROTO = DriveProtocol()


def _port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


class FaultBusServer:
    def __init__(self):
        self.port, self.cport = _port(), _port()
        self.key = secrets.token_hex(8)
        self.url = f'ws://127.0.0.1:{self.port}/'
        self.proc = None
        self.conn = None

    def start(self):
        env = dict(os.environ, **{KEY_ENV: self.key})
        self.proc = subprocess.Popen([sys.executable, '-m', 'pmsm_control.soak.fault_bus',
                                      '--port', str(self.port), '--control-port',
                                      str(self.cport), '--seed', '3'], env=env,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 30
        while True:
            try:
                self.conn = Client(('127.0.0.1', self.cport), authkey=self.key.encode())
                socket.create_connection(('127.0.0.1', self.port), 0.2).close()
                return self
            except OSError:
                assert self.proc.poll() is None, 'fault_bus exited'
                assert time.monotonic() < deadline, 'fault_bus did not start'
                time.sleep(0.05)

    def ask(self, *req):
        self.conn.send(req)
        return self.conn.recv()

    def stop(self):
        if self.proc and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(5)


@pytest.fixture
def fb():
    server = FaultBusServer().start()
    inverter = open_bus('remote', server.url)
    bridge = open_bus('remote', server.url)
    yield server, inverter, bridge
    close_bus(inverter)
    close_bus(bridge)
    server.stop()


def _feedback(bus, k):
    for frame in PROTO.encode_sample(k, 10.0, 1.0, 0.5, 1.5):
        bus.send(to_message(frame))


def _command(bus, k):
    bus.send(to_message(PROTO.encode_command(k, k, 0.0, 1.0, True)))


def _collect(bus, seconds=0.5):
    out, deadline = [], time.monotonic() + seconds
    while time.monotonic() < deadline:
        m = bus.recv(0.05)
        if m is not None:
            out.append((time.monotonic(), m))
    return out


def test_clean_bus_passes_everything(fb):
    server, inverter, bridge = fb
    for k in range(20):
        _feedback(inverter, k)
    got = _collect(bridge)
    assert len(got) == 40
    assert server.ask('stats')['frames'] == 40


def test_drop_duplicate_and_targets(fb):
    server, inverter, bridge = fb
    assert server.ask('set', 'drop', {'p': 1.0, 'targets': 'feedback'})['ok']
    for k in range(10):
        _feedback(inverter, k)
        _command(bridge, k)
    assert _collect(bridge) == []                     # feedback lost
    assert len(_collect(inverter)) == 10              # commands not targeted
    server.ask('clear', 'drop')
    server.ask('set', 'duplicate', {'p': 1.0, 'targets': 'command'})
    for k in range(10):
        _command(bridge, k)
    ids = [m.data[0] for _, m in _collect(inverter)]
    assert ids == sorted(list(range(10)) * 2)         # every command twice
    assert server.ask('stats')['duplicated'] == 10


def test_delay_and_reorder(fb):
    server, inverter, bridge = fb
    server.ask('set', 'delay', {'seconds': 0.2, 'targets': 'command'})
    t0 = time.monotonic()
    _command(bridge, 1)
    (t, m), = _collect(inverter, 0.6)
    assert t - t0 >= 0.2 and m.data[0] == 1
    server.ask('clear', 'delay')
    server.ask('set', 'reorder', {'p': 1.0, 'targets': 'command'})
    for k in range(6):
        _command(bridge, k)
        time.sleep(0.005)
    order = [m.data[0] for _, m in _collect(inverter)]
    assert sorted(order) == list(range(6)) and order != list(range(6)), order


def test_corrupt_frames_follow_the_traffic_and_never_masquerade(fb):
    server, inverter, bridge = fb
    server.ask('set', 'corrupt', {'fraction': 0.2})
    real = {bytes(to_message(f).data) for f in PROTO.encode_sample(0, 10.0, 1.0, 0.5, 1.5)}
    got, t_end = [], time.monotonic() + 2.0
    while time.monotonic() < t_end:
        _feedback(inverter, 0)
        while (m := bridge.recv(0.002)) is not None:
            got.append(m)
    got += [m for _, m in _collect(bridge, 0.3)]
    stats = server.ask('stats')
    # about 20 % of the clients' frames (the rate follows a 1 s window)
    assert 0.1 * stats['frames'] < stats['corrupt_sent'] < 0.3 * stats['frames'], stats
    foreign = [m for m in got if m.arbitration_id not in PROTO._by_id]
    wrong_dlc = [m for m in got if m.arbitration_id in PROTO._by_id
                 and m.dlc != PROTO.length(m.arbitration_id)]
    assert foreign and wrong_dlc
    for m in got:   # a protocol ID with its own DLC is only ever a real frame
        if m.arbitration_id in PROTO._by_id and m.dlc == PROTO.length(m.arbitration_id):
            assert bytes(m.data) in real, m


def test_bus_off_isolates_the_controller_and_tells_it(fb):
    server, inverter, bridge = fb
    _command(bridge, 0)                               # the server learns who the controller is
    assert len(_collect(inverter, 0.3)) == 1
    server.ask('set', 'bus_off', {})
    _feedback(inverter, 1)
    got = _collect(bridge, 0.3)
    assert len(got) == 1 and got[0][1].is_error_frame and got[0][1].arbitration_id & BUS_OFF_FLAG
    _command(bridge, 1)
    assert _collect(inverter, 0.3) == []
    server.ask('clear', 'bus_off')
    _command(bridge, 2)
    _feedback(inverter, 2)
    assert len(_collect(inverter, 0.3)) == 1 and len(_collect(bridge, 0.3)) == 2


def test_babble_at_full_load_blocks_lower_priority_frames(fb):
    server, inverter, bridge = fb
    server.ask('set', 'babble', {'id': 0x001})
    time.sleep(0.2)
    _command(bridge, 1)
    got = _collect(inverter, 0.5)
    server.ask('clear', 'babble')
    stats = server.ask('stats')
    assert stats['blocked_by_babble'] == 1 and stats['babble_sent'] > 1000, stats
    assert got and all(m.arbitration_id == 0x001 for _, m in got)


def test_restarted_server_serves_again_on_its_port(fb):
    server, inverter, bridge = fb
    server.stop()
    server.start()
    a, b = open_bus('remote', server.url), open_bus('remote', server.url)
    try:
        _command(a, 5)
        assert len(_collect(b, 0.3)) == 1
        assert server.ask('stats')['active'] == {}
    finally:
        close_bus(a)
        close_bus(b)
