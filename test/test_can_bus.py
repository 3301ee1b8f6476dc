"""drive_can/bus.py: opening buses from parameters, frames through real python-can buses."""
from __future__ import annotations

import socket
import subprocess
import sys
import time

import can
import pytest

from pmsm_control.drive_can import bus as B
from pmsm_control.drive_can.protocol import DriveProtocol

proto = DriveProtocol()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def start_can_server(port: int) -> subprocess.Popen:
    """python-can-remote server on loopback only; returns once it accepts clients."""
    proc = subprocess.Popen([sys.executable, '-m', 'can_remote', '-i', 'virtual', '-c',
                             'vcan0', '-H', '127.0.0.1', '-p', str(port)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        try:
            socket.create_connection(('127.0.0.1', port), 0.2).close()
            return proc
        except OSError:
            time.sleep(0.05)
    proc.kill()
    pytest.fail('python-can-remote server did not start')


@pytest.mark.parametrize('args, match', [
    (('nosuch', 'x'), 'unknown python-can interface'),
    (('virtual', ''), 'channel must not be empty'),
    (('virtual', 'x', 5_000_000), 'bitrate must be'),
    (('virtual', 'x', True), 'bitrate must be'),
    (('remote', '127.0.0.1:1'), 'URL ws://'),
    (('socketcan', 'nosuchcan7'), "no network interface 'nosuchcan7'"),
    (('udp_multicast', '239.74.163.2'), 'refused: sends every frame as IP multicast'),
])
def test_bad_parameters_are_named(args, match):
    with pytest.raises(B.BusOpenError, match=match):
        B.open_bus(*args)


def test_remote_server_not_running_is_a_clear_error():
    port = free_port()
    with pytest.raises(B.BusOpenError, match=rf"interface='remote' channel='ws://127.0.0.1:"
                                             rf"{port}/'.*refused"):
        B.open_bus('remote', f'ws://127.0.0.1:{port}/')


def test_virtual_bus_carries_protocol_frames():
    a, b = B.open_bus('virtual', 'h5-test'), B.open_bus('virtual', 'h5-test')
    try:
        a.send(B.to_message(proto.encode_command(5, 4, 12.5, -3.25, True)))
        msg = b.recv(2.0)
        assert proto.decode(msg.arbitration_id, msg.data) == (5, 4, 12.5, -3.25, True)
    finally:
        B.close_bus(a)
        B.close_bus(b)


def test_remote_bus_between_clients_and_a_dead_server():
    port = free_port()
    server = start_can_server(port)
    url = f'ws://127.0.0.1:{port}/'
    a, b = B.open_bus('remote', url), B.open_bus('remote', url)
    try:
        for frame in proto.encode_sample(9, 100.0, 1.0, 0.5, 2.0):
            a.send(B.to_message(frame))
        got = [b.recv(5.0) for _ in range(2)]
        assert [proto.decode(m.arbitration_id, m.data).counter for m in got] == [9, 9]
        server.terminate()
        server.wait(10)
        with pytest.raises(Exception):      # the reader sees the server go away
            for _ in range(50):
                b.recv(0.1)
    finally:
        B.close_bus(a)                       # must not raise on a dead connection
        B.close_bus(b)
        if server.poll() is None:
            server.kill()


def test_error_frames_are_described():
    text, off = B.describe_error_frame(can.Message(arbitration_id=0x40 | 0x4,
                                                   is_error_frame=True))
    assert off and 'bus-off' in text and 'controller problem' in text
    assert B.describe_error_frame(can.Message(arbitration_id=0x20,
                                              is_error_frame=True)) == ('no ACK', False)


def test_frames_heard_counts_only_frames_of_the_expected_length():
    """The node-ID check: a malformed frame on the command ID (the soak's corrupt
    frames) is not another controller; a well-formed one is."""
    import threading
    proto = DriveProtocol()
    cid, n = proto.command_id, proto.length(proto.command_id)
    sender = can.Bus(interface='virtual', channel='heard-check')

    def send(dlc):
        time.sleep(0.1)
        sender.send(can.Message(arbitration_id=cid, data=bytes(dlc), is_extended_id=False))

    try:
        for dlc, expect in ((n - 1, set()), (n, {cid})):
            t = threading.Thread(target=send, args=(dlc,))
            t.start()
            heard = B.frames_heard('virtual', 'heard-check', 1_000_000, {cid: n}, 0.5)
            t.join()
            assert heard == expect, (dlc, heard)
        t = threading.Thread(target=send, args=(n - 1,))     # a plain list: any length
        t.start()
        assert B.frames_heard('virtual', 'heard-check', 1_000_000, [cid], 0.5) == {cid}
        t.join()
    finally:
        sender.shutdown()
