"""Operating-system settings for the latency-critical threads (no ROS import).

Two knobs, both Linux scheduling, both optional and both reported rather than
fatal when the process may not use them:

- ``set_thread_priority(p)``: SCHED_FIFO priority ``p`` (1..99) for the *calling*
  thread (the inverter clock of motor_sim, the CAN reader of drive_bridge), the
  usual practice for control threads on Linux (ros2_control's controller manager
  does the same with its ``thread_priority``). It needs root or CAP_SYS_NICE (or an
  ``rtprio`` limit in /etc/security/limits.conf). The kernel's RT throttling
  (``/proc/sys/kernel/sched_rt_runtime_us``, 95 % by default) keeps a runaway
  thread from freezing the machine; our threads block on the bus between frames.
- ``pin_process(cpu)``: the whole process on one CPU. A CPython process whose
  threads hand each sample to one another (CAN reader -> controller -> CAN
  writer, and motor_sim's clock inside drive_stack) pays for every hand-over of the
  GIL across cores; on one core the hand-over is a plain context switch
  (benchmarks/bench_closed_loop.py prints closed_loop's lockstep rate pinned and
  unpinned, same run: 2754 and 2274 periods/s on the 2-core machine).
"""
from __future__ import annotations

import os

MAX_PRIORITY = 99


def set_thread_priority(priority: int) -> str | None:
    """SCHED_FIFO ``priority`` for the calling thread (0: leave it alone).

    Returns None on success (or for 0), else the reason it was not possible.
    """
    if priority == 0:
        return None
    if not 1 <= priority <= MAX_PRIORITY:
        return f'priority must be 0 (off) or 1..{MAX_PRIORITY}, got {priority}'
    if not hasattr(os, 'sched_setscheduler'):
        return 'SCHED_FIFO is not available on this platform'
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError:
        return (f'SCHED_FIFO priority {priority} not permitted (needs root, CAP_SYS_NICE '
                'or an rtprio limit); running with normal scheduling')
    except OSError as exc:
        return f'SCHED_FIFO priority {priority}: {exc}'
    return None


def floor_python_threads(priority: int) -> tuple[int, str | None]:
    """SCHED_FIFO ``priority`` for every Python thread of this process still under
    normal scheduling (the executor's main thread, the watchdogs); (threads set,
    None) or (0, the reason it was not possible). 0: nothing.

    Why: in one interpreter a SCHED_FIFO loop thread that wakes for its deadline must
    get the GIL. If a normal thread of the same process holds it and the machine's
    other processes preempt that thread, the loop thread waits until the scheduler
    gives the holder its CPU back: a few ms on a loaded machine, whatever the loop
    thread's own priority. At a FIFO priority above every normal process (and below
    the loop threads) a GIL holder cannot be preempted by them. Threads started
    later inherit the policy of the thread that starts them.
    """
    if priority == 0:
        return 0, None
    import threading
    n = 0
    for t in threading.enumerate():
        tid = t.native_id
        if tid is None:
            continue
        try:
            if os.sched_getscheduler(tid) != os.SCHED_OTHER:
                continue                    # a loop thread with its own priority
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
            n += 1
        except ProcessLookupError:
            continue                        # ended meanwhile
        except PermissionError:
            return 0, (f'SCHED_FIFO priority {priority} not permitted (needs root, '
                       'CAP_SYS_NICE or an rtprio limit)')
        except (OSError, AttributeError) as exc:
            return 0, f'SCHED_FIFO priority {priority}: {exc}'
    return n, None


def pin_process(cpu: int) -> str | None:
    """Run every thread of this process on CPU ``cpu``; None or the reason it failed."""
    if not hasattr(os, 'sched_setaffinity'):
        return 'CPU affinity is not available on this platform'
    allowed = sorted(os.sched_getaffinity(0))
    if cpu not in allowed:
        return f'CPU {cpu} is not available to this process (allowed: {allowed})'
    # pid 0 is the calling thread only: set every thread of the process, so that
    # threads started earlier (DDS, the CAN reader) move too; later ones inherit.
    for tid in os.listdir('/proc/self/task') if os.path.isdir('/proc/self/task') else ['0']:
        try:
            os.sched_setaffinity(int(tid), {cpu})
        except (ProcessLookupError, PermissionError):
            pass            # a thread that just ended, or one we may not move
    return None


def default_cpu() -> int | None:
    """The CPU ``closed_loop`` pins drive_stack to: the highest one this process may
    use, if it may use more than one (the others stay for the recorder and DDS)."""
    allowed = sorted(os.sched_getaffinity(0)) if hasattr(os, 'sched_getaffinity') else []
    return allowed[-1] if len(allowed) > 1 else None
