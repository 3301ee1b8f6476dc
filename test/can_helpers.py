"""Test helpers for CAN: a python-can-remote server (loopback only) and a scripted inverter.

The inverter here is the test playing the far end of the real protocol over a real
python-can bus (remote interface): it sends the DBC's feedback and status frames
and records every DriveCommand frame the bridge sends.
"""
from __future__ import annotations

import socket
import subprocess
import sys
import threading
import time

import pytest

from pmsm_control.drive_can import bus as canbus
from pmsm_control.drive_can.protocol import Command, DriveProtocol
from pmsm_control.drive_interface import DriveState


def free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


class CanServer:
    """``python -m can_remote -i virtual -c vcan0 -H 127.0.0.1 -p PORT``, restartable."""

    def __init__(self, port: int | None = None):
        self.port = port or free_port()
        self.url = f'ws://127.0.0.1:{self.port}/'
        self.proc: subprocess.Popen | None = None

    def start(self, timeout: float = 30.0) -> 'CanServer':
        self.proc = subprocess.Popen(
            [sys.executable, '-m', 'can_remote', '-i', 'virtual', '-c', 'vcan0',
             '-H', '127.0.0.1', '-p', str(self.port)],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                pytest.fail(f'python-can-remote server exited with {self.proc.returncode}')
            try:
                socket.create_connection(('127.0.0.1', self.port), 0.2).close()
                return self
            except OSError:
                time.sleep(0.05)
        self.stop()
        pytest.fail('python-can-remote server did not start')

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self.proc = None


class Inverter:
    """The drive's side of the protocol on a remote bus.

    ``run(period)`` sends one sample (both feedback frames) every period and a
    DriveStatus every ``status_every`` samples from a thread; ``commands`` collects
    (monotonic time, Command) of every DriveCommand frame received.
    """

    def __init__(self, url: str, proto: DriveProtocol):
        self.url = url
        self.proto = proto
        self.bus = canbus.open_bus('remote', url)
        self.commands: list[tuple[float, Command]] = []
        self.k = 0
        self.state, self.faults, self.u_dc = DriveState.ENABLED, 0, 311.0
        self._acknowledged = False       # a disable seen while in FAULT
        self.feeding = threading.Event()
        self.idle = threading.Event()      # set by the sender while it is not feeding
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._threads = [threading.Thread(target=self._rx, daemon=True),
                         threading.Thread(target=self._tx, daemon=True)]
        self.period = 1e-3
        self.status_every = 10
        for t in self._threads:
            t.start()

    def sample_values(self, k: int) -> tuple[float, float, float, float]:
        """omega, theta, i_d, i_q of sample k (distinct per sample, inside every range)."""
        return 10.0 + 0.001 * k, (0.01 * k) % 6.28, -0.5, 0.001 * (k % 1000)

    def send(self, frame: tuple[int, bytes]) -> None:
        with self._lock:
            self.bus.send(canbus.to_message(frame))

    def send_raw(self, frame_id: int, data: bytes, **kw) -> None:
        import can
        with self._lock:
            self.bus.send(can.Message(arbitration_id=frame_id, data=data,
                                      is_extended_id=kw.get('is_extended_id', False),
                                      check=False))

    def send_sample(self, k: int | None = None) -> int:
        """Both feedback frames of sample k (default: the next one); returns k."""
        if k is None:
            k = self.k
            self.k += 1
        for frame in self.proto.encode_sample(k % 256, *self.sample_values(k)):
            self.send(frame)
        if k % self.status_every == 0:
            self.send_status(k)
        return k

    def send_status(self, k: int | None = None) -> None:
        k = self.k if k is None else k
        self.send(self.proto.encode_status(k % 256, self.state, self.faults, self.u_dc))

    def k_of(self, omega: float) -> int:
        """The sample counter k a feedback omega belongs to (sample_values)."""
        return round((omega - 10.0) / 0.001)

    def pause(self, timeout: float = 20.0) -> int:
        """Stop feeding and return once no sample is on its way out; returns the number
        of samples sent (the last one is k - 1). A sample being sent when this is called
        is finished first, so nothing follows the return."""
        self.idle.clear()
        self.feeding.clear()
        if not self.idle.wait(timeout):
            pytest.fail(f'the inverter did not stop feeding within {timeout:g} s')
        return self.k

    def _tx(self) -> None:
        next_t = time.monotonic()
        while not self._stop.is_set():
            if not self.feeding.is_set():
                self.idle.set()            # nothing in flight from here (pause())
                self.feeding.wait(0.05)
                next_t = time.monotonic()
                continue
            try:
                self.send_sample()
            except Exception:  # noqa: BLE001 - server stopped under us: keep trying
                time.sleep(0.05)
            next_t += self.period
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            else:
                next_t = time.monotonic()

    def _rx(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.bus.recv(0.05)
            except Exception:  # noqa: BLE001 - server gone: wait for reconnect()
                time.sleep(0.05)
                continue
            if msg is None or msg.arbitration_id != self.proto.command_id:
                continue
            cmd = self.proto.decode(msg.arbitration_id, msg.data)
            self.commands.append((time.monotonic(), cmd))
            # The DBC's rule for a latched fault: a disable, then an enable clears it.
            if self.state == DriveState.FAULT:
                if not cmd.enable:
                    self._acknowledged = True
                elif self._acknowledged:
                    self.state, self.faults, self._acknowledged = DriveState.ENABLED, 0, False
                    self._status_now()
            elif self.state == DriveState.ENABLED and not cmd.enable:
                self.state = DriveState.DISABLED    # gates off, reported at once
                self._status_now()
            elif self.state == DriveState.DISABLED and cmd.enable:
                self.state = DriveState.ENABLED
                self._status_now()

    def _status_now(self) -> None:
        try:
            # taken at the sample sent last: a status counter must not run ahead of the
            # periodic ones (the bridge drops a status whose counter goes back)
            self.send_status(max(self.k - 1, 0))
        except Exception:  # noqa: BLE001 - server stopped under us
            pass

    def reconnect(self) -> None:
        """After a server restart: a new connection (a real node would just stay on)."""
        with self._lock:
            canbus.close_bus(self.bus)
            self.bus = canbus.open_bus('remote', self.url)

    def close(self) -> None:
        self._stop.set()
        self.feeding.clear()
        for t in self._threads:
            t.join(2.0)
        canbus.close_bus(self.bus)

    def commands_since(self, t0: float) -> list[Command]:
        return [c for t, c in list(self.commands) if t >= t0]
