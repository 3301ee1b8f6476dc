"""The bring-up's child processes (bringup/processes.py): how they are stopped."""
import signal
import sys
import time

from pmsm_control.bringup.processes import Child


def test_stop_interrupts_a_child_even_when_the_bring_up_ignores_sigint(tmp_path):
    """A shell starts a background job (`closed_loop ... &`) with SIGINT ignored and a
    child inherits that: a child without a handler of its own (the CAN server) would
    ignore stop()'s SIGINT and be SIGKILLed (-9) after the timeout. The child gets
    SIGINT back and ends on it (KeyboardInterrupt, then the signal: exit -2)."""
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        child = Child('sleeper', [sys.executable, '-c',
                                  "print('up', flush=True); import time; time.sleep(60)"],
                      tmp_path, env=None)
    finally:
        signal.signal(signal.SIGINT, old)
    deadline = time.monotonic() + 30.0
    while 'up' not in child.log_path.read_text() and time.monotonic() < deadline:
        time.sleep(0.02)                 # the interpreter is up, in its sleep
    code = child.stop(timeout=10.0)
    assert code == -signal.SIGINT, (code, child.log_path.read_text())
    assert 'KeyboardInterrupt' in child.log_path.read_text()
