"""Processes of a bring-up: the python-can-remote server and the installed nodes.

What closed_loop, the process tests and the benchmark share: start each part as a
separate process (the installed executable, exactly what ``ros2 run`` starts),
its output in a log file, the parent's environment whole (the rclpy wheels
re-exec through a bootstrapper that needs it, docs/platform.md) plus
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST; notice at once when one dies; stop them
all in order (SIGINT, then SIGKILL of the process group), and never leave one
behind: each child also gets SIGTERM if this process dies (PR_SET_PDEATHSIG).
No ROS import here.
"""
from __future__ import annotations

import ctypes
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

PACKAGE = 'pmsm_control'


class BringupError(RuntimeError):
    """A part did not start, died or did not come up; the message says which and why."""


def executable_dir() -> Path:
    """lib/pmsm_control of the installed package (ament index, else beside argv[0])."""
    try:
        from ament_index_python.packages import get_package_prefix
        d = Path(get_package_prefix(PACKAGE)) / 'lib' / PACKAGE
        if d.is_dir():
            return d
    except Exception:  # noqa: BLE001 - not sourced: the executables sit beside this one
        pass
    return Path(sys.argv[0]).resolve().parent


def child_env(extra: dict | None = None) -> dict:
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONUNBUFFERED'] = '1'
    env.update(extra or {})
    return env


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


# Looked up once here: the pre-exec hook below runs between fork and exec, where a
# dlopen (a lock another thread may hold) must not happen.
try:
    _PRCTL = ctypes.CDLL(None, use_errno=True).prctl if sys.platform.startswith('linux') else None
except (OSError, AttributeError):
    _PRCTL = None


def _child_setup() -> None:  # pragma: no cover - runs in the child before exec
    # SIGINT (what stop() sends) acts even where the bring-up itself runs with it
    # ignored: a shell starts a background job (`cmd &`) so, and a child inherits
    # that; a node that installs no handler of its own (the CAN server) then ignored
    # stop()'s SIGINT and was SIGKILLed 10 s later
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    if _PRCTL:
        _PRCTL(1, int(signal.SIGTERM))   # PR_SET_PDEATHSIG: die with the bring-up


class Child:
    """One process of the bring-up, its output in ``log_path``."""

    def __init__(self, name: str, argv: list[str], log_dir: Path, env: dict):
        self.name = name
        self.argv = argv
        self.log_path = log_dir / f'{name}.log'
        self._log = open(self.log_path, 'wb')
        try:
            self.popen = subprocess.Popen(argv, env=env, stdout=self._log,
                                          stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                          start_new_session=True,
                                          preexec_fn=_child_setup)
        except OSError as exc:
            self._log.close()
            raise BringupError(f'{name}: cannot start {argv[0]} ({exc.strerror})') from None

    def alive(self) -> bool:
        return self.popen.poll() is None

    def tail(self, lines: int = 5) -> str:
        self._log.flush()
        text = self.log_path.read_text(errors='replace').strip().splitlines()
        return ' | '.join(text[-lines:])

    def stop(self, timeout: float = 10.0) -> int | None:
        """SIGINT, wait ``timeout`` s, then SIGKILL the whole process group."""
        if self.popen.poll() is None:
            try:
                self.popen.send_signal(signal.SIGINT)
                self.popen.wait(timeout)
            except subprocess.TimeoutExpired:
                pass
        if self.popen.poll() is None:
            try:
                os.killpg(self.popen.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self.popen.wait(5.0)
        if not self._log.closed:
            self._log.close()
        return self.popen.returncode


class Bringup:
    """The set of children of one run; a context manager that stops them all."""

    def __init__(self, log_dir: Path, env: dict | None = None):
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.env = env or child_env()
        self.children: list[Child] = []
        self.exe_dir = executable_dir()
        self.can_url = ''

    def __enter__(self) -> 'Bringup':
        return self

    def __exit__(self, *exc) -> None:
        self.stop_all()

    def start(self, name: str, *args: str, log_name: str | None = None) -> Child:
        """Start the installed executable ``name`` with ``args``."""
        path = self.exe_dir / name
        if not path.exists():
            raise BringupError(f'{name}: {path} not found (build the package first)')
        child = Child(log_name or name, [str(path), *args], self.log_dir, self.env)
        self.children.append(child)
        return child

    def start_can_server(self, timeout: float = 20.0) -> str:
        """python-can-remote on 127.0.0.1 and a free port; returns the channel URL."""
        port = free_port()
        child = Child('can_server', [sys.executable, '-m', 'can_remote', '-i', 'virtual',
                                     '-c', 'vcan0', '-H', '127.0.0.1', '-p', str(port)],
                      self.log_dir, self.env)
        self.children.append(child)
        deadline = time.monotonic() + timeout
        while True:
            try:
                socket.create_connection(('127.0.0.1', port), 0.2).close()
                break
            except OSError:
                if not child.alive():
                    raise BringupError(f'can_server exited with code {child.popen.returncode} '
                                       f'({child.tail()})') from None
                if time.monotonic() > deadline:
                    raise BringupError(f'can_server did not listen on 127.0.0.1:{port} '
                                       f'within {timeout:g} s') from None
                time.sleep(0.05)
        self.can_url = f'ws://127.0.0.1:{port}/'
        return self.can_url

    def check_alive(self) -> None:
        """BringupError naming the first child that has exited."""
        for c in self.children:
            rc = c.popen.poll()
            if rc is not None:
                raise BringupError(f'{c.name} exited with code {rc} '
                                   f'(log {c.log_path}: {c.tail(3)})')

    def view(self, prefix: str) -> 'AxisView':
        """The children of one axis (names starting with ``prefix``), plus the shared bus."""
        return AxisView(self, prefix)

    def get(self, name: str) -> Child | None:
        return next((c for c in self.children if c.name == name), None)

    def stop(self, name: str, timeout: float = 10.0) -> int | None:
        c = self.get(name)
        return c.stop(timeout) if c else None

    def stop_all(self, timeout: float = 10.0) -> None:
        """Stop every child, the last started first (the CAN server goes last)."""
        for c in reversed(self.children):
            c.stop(timeout)


class AxisView:
    """One axis of a multi-axis bring-up: the Bringup's interface over the children
    whose names start with ``prefix`` (``axis1_drive_stack``, ...). ``check_alive``
    watches those and the shared CAN server only, so that a dead process of one axis
    ends that axis's run, not the others'."""

    SHARED = ('can_server',)

    def __init__(self, bringup: Bringup, prefix: str):
        self.bringup = bringup
        self.prefix = prefix
        self.log_dir = bringup.log_dir
        self.exe_dir = bringup.exe_dir

    @property
    def can_url(self) -> str:
        return self.bringup.can_url

    def start(self, name: str, *args: str, log_name: str | None = None) -> Child:
        return self.bringup.start(name, *args, log_name=self.prefix + (log_name or name))

    def start_can_server(self, timeout: float = 20.0) -> str:
        return self.bringup.can_url or self.bringup.start_can_server(timeout)

    def get(self, name: str) -> Child | None:
        return self.bringup.get(self.prefix + name)

    def stop(self, name: str, timeout: float = 10.0) -> int | None:
        return self.bringup.stop(self.prefix + name, timeout)

    def check_alive(self) -> None:
        for c in self.bringup.children:
            if c.name.startswith(self.prefix) or c.name in self.SHARED:
                rc = c.popen.poll()
                if rc is not None:
                    raise BringupError(f'{c.name} exited with code {rc} '
                                       f'(log {c.log_path}: {c.tail(3)})')

    def stop_all(self, timeout: float = 10.0) -> None:
        """Stop this axis's children, the last started first (not the shared server)."""
        for c in reversed(self.bringup.children):
            if c.name.startswith(self.prefix):
                c.stop(timeout)
