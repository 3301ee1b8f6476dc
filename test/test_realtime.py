"""pmsm_control/realtime.py: SCHED_FIFO for one thread, the process on one CPU.

Each test runs in a thread (or a child process) of its own, so that pytest's own
threads keep their scheduling.
"""
from __future__ import annotations

import os
import subprocess
import sys
import threading

import pytest

from pmsm_control import realtime


def in_thread(fn):
    out = {}
    t = threading.Thread(target=lambda: out.update(result=fn(), policy=os.sched_getscheduler(0)))
    t.start()
    t.join()
    return out


def test_zero_means_leave_alone_and_out_of_range_is_a_reason():
    r = in_thread(lambda: realtime.set_thread_priority(0))
    assert r['result'] is None and r['policy'] == os.SCHED_OTHER
    assert 'must be 0 (off) or 1..99' in realtime.set_thread_priority(120)


def test_fifo_priority_is_set_or_refused_with_the_reason():
    r = in_thread(lambda: realtime.set_thread_priority(10))
    if r['result'] is None:
        assert r['policy'] == os.SCHED_FIFO
    else:   # an unprivileged run: a reason, normal scheduling kept
        assert 'not permitted' in r['result'] and r['policy'] == os.SCHED_OTHER


def test_pin_process_moves_every_thread_and_rejects_a_missing_cpu():
    code = (
        'import os, threading, time, sys\n'
        'from pmsm_control.realtime import pin_process\n'
        'ev = threading.Event()\n'
        't = threading.Thread(target=ev.wait); t.start()\n'
        'cpu = max(os.sched_getaffinity(0))\n'
        'assert pin_process(cpu) is None\n'
        'tids = os.listdir("/proc/self/task")\n'
        'assert all(os.sched_getaffinity(int(x)) == {cpu} for x in tids), tids\n'
        'assert "not available" in pin_process(4096)\n'
        'ev.set(); t.join(); print("ok")\n')
    r = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.strip() == 'ok', r.stderr


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason='one CPU: nothing to choose')
def test_default_cpu_is_the_highest_allowed():
    assert realtime.default_cpu() == max(os.sched_getaffinity(0))


def test_floor_python_threads_sets_the_normal_ones_and_keeps_the_loop_threads():
    """In a child process: a normal thread gets the floor priority, a thread that set
    its own SCHED_FIFO priority keeps it (or, unprivileged, the reason comes back)."""
    code = (
        'import os, threading\n'
        'from pmsm_control.realtime import floor_python_threads, set_thread_priority\n'
        'ev, ready = threading.Event(), threading.Event()\n'
        'err = {}\n'
        'def loop():\n'
        '    err["loop"] = set_thread_priority(20); ready.set(); ev.wait()\n'
        'a = threading.Thread(target=ev.wait); a.start()\n'
        'b = threading.Thread(target=loop); b.start(); ready.wait()\n'
        'assert floor_python_threads(0) == (0, None)\n'
        'n, why = floor_python_threads(2)\n'
        'if why is None:\n'
        '    assert err["loop"] is None\n'
        '    assert n == 2, n   # the main thread and a; b had its own\n'
        '    assert os.sched_getscheduler(a.native_id) == os.SCHED_FIFO\n'
        '    assert os.sched_getparam(a.native_id).sched_priority == 2\n'
        '    assert os.sched_getparam(b.native_id).sched_priority == 20\n'
        'else:\n'
        '    assert "not permitted" in why and n == 0\n'
        'ev.set(); a.join(); b.join(); print("ok")\n')
    r = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.strip() == 'ok', r.stderr
