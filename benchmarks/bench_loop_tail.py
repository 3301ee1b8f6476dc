#!/usr/bin/env python3
"""Where the real-time loop's own tail comes from: the loop taken apart, beside the
machine's floor, in one run.

    tools/run-local .venv/bin/python benchmarks/bench_loop_tail.py [--duration 30]
        [--rounds 1] [--variants a,b,...]

The bare 1 kHz SCHED_FIFO sleep loop of bench_closed_loop.py (the machine's floor:
its wake-ups more than 1 ms late) and drive_stack in real time on python-can's
virtual bus, pinned to the same CPU, SCHED_FIFO 50 for the inverter clock and the
CAN reader, GIL switch interval 0.1 ms (closed_loop's real-time wiring), motor_sim
applying each command from the next period, built up part by part:

    inverter          motor_sim alone: its clock, the plant, the feedback frames
    inverter+bridge   + drive_bridge: the CAN reader, its watchdog, /drive/state
    full              + speed_controller answering every sample in the reader thread
                      (the loop: command, then /drive/command and the operator topics)
    full-quiet        the same with the controller's operator topics and the
                      bridge's /drive/state not published (publish_observed false:
                      observers only; the loop is the same): what publishing on the
                      loop thread costs
    full-floor        drive_stack --thread-priority 1: the executor's thread and the
                      watchdogs SCHED_FIFO 1, so that the machine's other processes
                      cannot preempt a thread of ours that holds the GIL
    full-clock51      the inverter clock above the CAN reader (51 against 50)
    full-floor-clock51  both
    full-best-quiet   full-floor-clock51 with the observer topics not published: what
                      publishing after the command costs the command's latency
    full-best-watched   full-floor-clock51 with a subscriber in another process to what
                      closed_loop's scenario driver took (/d1_hat at 1 kHz) and takes
                      (the true state, ~/observed, /diagnostics): what a remote
                      subscriber to a topic published on the loop thread costs
    full-best-watched-quiet  the same, the observers not published (only the batches,
                      true state and ~/observed, 50 samples per message, and
                      diagnostics cross): closed_loop's real-time wiring
    full-best-watched-quiet-batch500  the same with 500 samples per batch: what the
                      batches' writes cost

For each: motor_sim's missed cycles (wake-ups more than one period late) as a ratio
to the bare loop's late wake-ups in the same round, its lateness p99/max and, where a
controller answers, the feedback -> command latency p50/p99/max at motor_sim. Rounds
interleave the bare loop and the variants so that a change of the machine's load
falls on all of them alike; the load average is printed with every figure.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from pmsm_control.bringup.processes import child_env, executable_dir  # noqa: E402
from pmsm_control.bringup.run_setup import REALTIME_SWITCH_INTERVAL  # noqa: E402
from pmsm_control.realtime import default_cpu  # noqa: E402

sys.path.insert(0, str(REPO / 'benchmarks'))
from bench_closed_loop import deadline_loop  # noqa: E402

ALL = 'motor_sim,drive_bridge,speed_controller'
#: name -> (nodes, options): quiet (observer topics off), floor (--thread-priority 1 for
#: the other Python threads), clock (motor_sim's clock priority; the reader has 50)
VARIANTS = {
    'inverter': ('motor_sim', {}),
    'inverter+bridge': ('motor_sim,drive_bridge', {}),
    'full': (ALL, {}),
    'full-quiet': (ALL, {'quiet': True}),
    'full-floor': (ALL, {'floor': 1}),
    'full-clock51': (ALL, {'clock': 51}),
    'full-floor-clock51': (ALL, {'floor': 1, 'clock': 51}),
    'full-best-quiet': (ALL, {'floor': 1, 'clock': 51, 'quiet': True}),
    'full-best-watched': (ALL, {'floor': 1, 'clock': 51, 'watch': True}),
    'full-best-watched-quiet': (ALL, {'floor': 1, 'clock': 51, 'watch': True, 'quiet': True}),
    'full-best-watched-quiet-batch500': (ALL, {'floor': 1, 'clock': 51, 'watch': True,
                                               'quiet': True, 'batch': 500}),
}

#: the outside subscriber of the '-watched' variants (closed_loop's driver's topics)
WATCHER = '''
import rclpy, sys
from rclpy.qos import QoSProfile, HistoryPolicy, ReliabilityPolicy
from std_msgs.msg import Float64, Float64MultiArray
from diagnostic_msgs.msg import DiagnosticArray
rclpy.init()
n = rclpy.create_node('watcher')
deep = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100000,
                  reliability=ReliabilityPolicy.RELIABLE)
got = [0]
def cb(m): got[0] += 1
n.create_subscription(Float64MultiArray, '/motor_sim/true_state', cb, deep)
n.create_subscription(Float64, '/d1_hat', cb, deep)
n.create_subscription(Float64MultiArray, '/speed_controller/observed', cb, deep)
n.create_subscription(DiagnosticArray, '/diagnostics', cb, 100)
print('watching', flush=True)
try:
    rclpy.spin(n)
except BaseException:
    pass
print('received', got[0], flush=True)
'''


def params(tmp: Path, name: str, quiet: bool, clock: int, batch: int = 50) -> Path:
    stats = tmp / f'{name}.json'
    bus = "interface: virtual\n    channel: tail"
    text = f"""motor_sim:
  ros__parameters:
    {bus}
    mode: realtime
    apply_at: next_period
    realtime_priority: {clock}
    true_state_batch: {batch}
    stats_file: {stats}
drive_bridge:
  ros__parameters:
    {bus}
    realtime_priority: 50
    publish_observed: {'false' if quiet else 'true'}
speed_controller:
  ros__parameters:
    publish_observed: {'false' if quiet else 'true'}
    observed_batch: {batch}
"""
    f = tmp / f'{name}.yaml'
    f.write_text(text)
    return f


def run_stack(tmp: Path, name: str, nodes: str, duration: float, opts: dict) -> dict:
    f = params(tmp, name, opts.get('quiet', False), opts.get('clock', 50), opts.get('batch', 50))
    cpu = default_cpu()
    cmd = [str(executable_dir() / 'drive_stack'), '--nodes', nodes,
           '--switch-interval', str(REALTIME_SWITCH_INTERVAL)]
    if cpu is not None:
        cmd += ['--cpu', str(cpu)]
    if opts.get('floor'):
        cmd += ['--thread-priority', str(opts['floor'])]
    cmd += ['--ros-args', '--params-file', str(f)]
    env = child_env({'ROS_LOG_DIR': str(tmp / 'ros_log')})
    watcher = None
    if opts.get('watch'):
        watcher = subprocess.Popen([sys.executable, '-c', WATCHER], env=env,
                                   stdout=subprocess.PIPE, text=True)
        watcher.stdout.readline()
    log = open(tmp / f'{name}.log', 'w')
    p = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env)
    stats = tmp / f'{name}.json'
    try:
        # the clock starts once every node is up (the bridge opens its bus last):
        # measure `duration` s from there
        ready = 'CAN bus' if 'drive_bridge' in nodes else 'inverter, Ts'
        t0 = time.monotonic()
        while not (tmp / f'{name}.log').read_text().count(ready):
            if p.poll() is not None or time.monotonic() - t0 > 120:
                raise SystemExit(f'drive_stack did not start: {(tmp / f"{name}.log").read_text()[-800:]}')
            time.sleep(0.2)
        time.sleep(duration + 3.0)
    finally:
        p.send_signal(signal.SIGINT)
        p.wait(60)
        log.close()
        if watcher is not None:
            watcher.send_signal(signal.SIGINT)
            out = watcher.communicate(timeout=30)[0]
    doc = json.loads(stats.read_text())
    if watcher is not None:
        doc['watched'] = int(out.split()[-1]) if 'received' in out else 0
    return doc


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--duration', type=float, default=30.0)
    ap.add_argument('--rounds', type=int, default=1)
    ap.add_argument('--variants', default=','.join(VARIANTS))
    args = ap.parse_args()
    names = args.variants.split(',')
    for n in names:
        if n not in VARIANTS:
            print(f'error: --variants: unknown variant {n!r} (known: {", ".join(VARIANTS)})',
                  file=sys.stderr)
            return 2
    with tempfile.TemporaryDirectory(prefix='bench_loop_tail-') as d:
        tmp = Path(d)
        for r in range(args.rounds):
            la = os.getloadavg()[0]
            floor = deadline_loop(args.duration)
            base = max(floor['late_over_1ms'], 1)
            print(f"round {r + 1}  bare loop ({floor['policy']}), {args.duration:g} s, load "
                  f"{la:.1f}: late > 1 ms {floor['late_over_1ms']}, p99 {floor['p99_ms']:.3f} ms, "
                  f"max {floor['max_ms']:.2f} ms", flush=True)
            for n in names:
                nodes, opts = VARIANTS[n]
                la = os.getloadavg()[0]
                s = run_stack(tmp, f'r{r}-{n}', nodes,
                              args.duration, opts)
                lat = ''
                if s.get('latency_n'):
                    lat = (f", latency p50 {1e3 * s['latency_p50_s']:.3f} p99 "
                           f"{1e3 * s['latency_p99_s']:.3f} max {1e3 * s['latency_max_s']:.2f} ms"
                           f" ({s['latency_n']} answered)")
                print(f"round {r + 1}  {n:16s} load {la:.1f}: {s['periods']} periods, missed "
                      f"{s['missed']} = {s['missed'] / base:.1f} x floor, lateness p99 "
                      f"{1e3 * s['lateness_p99_s']:.3f} max {1e3 * s['lateness_max_s']:.2f} ms{lat}; "
                      f"state {s['state']}, trips {s['trips']}"
                      + (f", watcher received {s['watched']}" if 'watched' in s else ''),
                      flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
