"""Shared fixtures: ROS environment confined to loopback, installed executables.

Every ROS process a test starts (and this pytest process itself) runs with
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a ROS_DOMAIN_ID of its own, so that
parallel runs do not see each other and nothing leaves the machine.
Process-level tests run the colcon-installed executables
``$PMSM_INSTALL_BASE/pmsm_control/lib/pmsm_control/<name>`` (what ``ros2 run``
starts on a ROS machine); ``make test`` builds them first.
"""
from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
INSTALL_BASE = Path(os.environ.get('PMSM_INSTALL_BASE', REPO / 'install'))

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
# One domain per pytest run (0..101 are valid everywhere; avoid 0, the default).
os.environ.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(1, 101)))
os.environ.setdefault('ROS_LOG_DIR', str(REPO / 'log' / 'ros'))


def executable(name: str) -> Path:
    """Path of an installed executable; skip with a clear reason if not built."""
    path = INSTALL_BASE / 'pmsm_control' / 'lib' / 'pmsm_control' / name
    if not path.exists():
        pytest.fail(f'{path} not found: run `make build` (or make test) first')
    return path


class Proc:
    """An installed executable running in its own process, output to a file."""

    def __init__(self, name: str, args: list[str], env: dict, log_dir: Path):
        self.name = name
        self.log_path = log_dir / f'{name}-{len(list(log_dir.glob(name + "*")))}.log'
        self._log = open(self.log_path, 'wb')
        self.popen = subprocess.Popen(
            [str(executable(name)), *args], env=env, stdout=self._log,
            stderr=subprocess.STDOUT, start_new_session=True)

    def output(self) -> str:
        """Everything the process printed so far (also after stop())."""
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors='replace')

    def stop(self, sig=signal.SIGINT, timeout: float = 10.0) -> int:
        if self.popen.poll() is None:
            self.popen.send_signal(sig)
            try:
                self.popen.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.popen.pid, signal.SIGKILL)
                self.popen.wait(5)
        if not self._log.closed:
            self._log.close()
        return self.popen.returncode

    def kill9(self) -> None:
        os.killpg(self.popen.pid, signal.SIGKILL)
        self.popen.wait(5)


@pytest.fixture
def ros_env(tmp_path) -> dict:
    """Environment for child ROS processes (whole parent env, LOCALHOST, own logs)."""
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_LOG_DIR'] = str(tmp_path / 'ros_log')
    env['PYTHONUNBUFFERED'] = '1'
    return env


@pytest.fixture
def spawn(ros_env, tmp_path):
    """Start installed executables; all are stopped (SIGINT, then SIGKILL) at teardown."""
    procs: list[Proc] = []

    def _spawn(name: str, *args: str, env: dict | None = None) -> Proc:
        proc = Proc(name, list(args), env or ros_env, tmp_path)
        procs.append(proc)
        return proc

    yield _spawn
    for proc in reversed(procs):
        proc.stop()


#: set by ``make test`` (and tools/mutation_check): every part the suite uses is installed,
#: so a missing one fails the run instead of skipping tests unseen
FULL_RUN = os.environ.get('PMSM_FULL_TEST') == '1'


def missing(reason: str) -> None:
    """A part the test needs is not there: fail under ``make test`` (PMSM_FULL_TEST=1),
    skip in a plain pytest run, saying why either way."""
    if FULL_RUN:
        pytest.fail(f'{reason}; make test needs it (PMSM_FULL_TEST=1)', pytrace=False)
    pytest.skip(f'{reason} (a plain pytest run: skipped; under make test, which sets '
                'PMSM_FULL_TEST=1, this fails)', allow_module_level=True)


def import_required(name: str):
    """``import name``, or missing() with the import error."""
    import importlib
    try:
        return importlib.import_module(name)
    except ImportError as exc:
        missing(f'{name} cannot be imported ({exc})')


def wait_for(predicate, timeout: float, interval: float = 0.02, what: str = 'condition'):
    """Poll ``predicate`` until true; fail the test with ``what`` on timeout."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(interval)
    pytest.fail(f'timed out after {timeout:g} s waiting for {what}')


@pytest.fixture(scope='module')
def ros():
    """rclpy's default context for this module's in-test nodes (LOCALHOST, above).
    Another module of the same run may have initialised it already: then it is left
    to that one."""
    import rclpy
    owner = not rclpy.ok()
    if owner:
        rclpy.init()
    yield
    if owner:
        rclpy.try_shutdown()


@pytest.fixture
def python_exe() -> str:
    return sys.executable
