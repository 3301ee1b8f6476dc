#!/usr/bin/env python3
"""Latency of the speed_controller loop, beside the bare control step of the same run.

    tools/run-local .venv/bin/python benchmarks/bench_speed_controller.py [--duration 60]
        [--rate 1000] [--controller bntsmc_ftdo]

The installed ``speed_controller`` runs in its own process; this script is the drive
(another process): a publishing thread sends /drive/state at ``--rate`` Hz on an
absolute schedule (not lockstep: the drive does not wait), the plant model
(model/pmsm.py) is stepped by one period with the newest command received. One run
gives, for every sample:

1. in the node: /drive/state callback entry -> /drive/command published (the node's
   own histogram, read from its last /diagnostics: ``loop_time_total_p50/p99_us``);
2. round trip: state published here -> its command received here (perf_counter);
3. the bare control step inside the node (shaper + Controller.step,
   ``step_time_total_*``), and as a baseline without ROS the same law's
   ``Controller.step`` timed here in a tight loop.

Lost samples (a state with no command) and the node's seq gaps are printed too.
Figures depend on the machine's load: compare ratios, not absolute times.
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

import rclpy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.signals import SignalHandlerOptions  # noqa: E402
from std_msgs.msg import Float64, Float64MultiArray  # noqa: E402

from pmsm_control.control.base import Measurement, Reference  # noqa: E402
from pmsm_control.control.speed_controller_params import build_config  # noqa: E402
from pmsm_control.drive_can.protocol import ENABLED, status_word  # noqa: E402
from pmsm_control.model.pmsm import PMSM  # noqa: E402
from pmsm_control.nodes.ros_msgs import (LOOP_QOS, SETPOINT_QOS, DriveState,  # noqa: E402
                                         pack_state, unpack_command)


def pct(a, q) -> float:
    return float(np.percentile(a, q)) if len(a) else float('nan')


def bare_step_us(controller: str, n: int = 20_000) -> np.ndarray:
    """Controller.step alone, one call timed at a time (same clock as the node)."""
    law = build_config({'controller': controller}).make_controller()
    meas, ref = Measurement(0.1, 1.0, 50.0), Reference(50.0, 0.0, 0.0)
    for _ in range(1000):
        law.step(meas, ref)
    out = np.empty(n)
    clock = time.perf_counter_ns
    for i in range(n):
        t0 = clock()
        law.step(meas, ref)
        out[i] = clock() - t0
    return out / 1e3


class Driver:
    def __init__(self, node, rate: float, n: int):
        self.node, self.Ts, self.n = node, 1.0 / rate, n
        self.t_pub = np.zeros(n, dtype=np.int64)
        self.t_rx = np.zeros(n, dtype=np.int64)
        self.plant = PMSM()
        self.plant.step(0.0, 0.0, 0.0, self.Ts)     # compile/load the kernel before timing
        self.plant.reset()
        self.u = (0.0, 0.0)
        self.lock = threading.Lock()
        self.pub = node.create_publisher(Float64MultiArray, '/drive/state', LOOP_QOS)
        node.create_subscription(Float64MultiArray, '/drive/command', self.on_command, LOOP_QOS)
        self.diag = {}
        node.create_subscription(DiagnosticArray, '/diagnostics', self.on_diag, 10)
        self.word = float(status_word(ENABLED, 0))

    def on_command(self, msg):
        t = time.perf_counter_ns()
        c = unpack_command(msg)
        k = int(c.seq)
        if 0 <= k < self.n and c.enable == 1.0 and self.t_rx[k] == 0:
            self.t_rx[k] = t
            with self.lock:
                self.u = (c.u_d, c.u_q)

    def on_diag(self, msg):
        for st in msg.status:
            if st.name == 'speed_controller: control loop':
                self.diag = {kv.key: kv.value for kv in st.values}

    def publish_loop(self, load: float):
        """Publish state k at t0 + k Ts (absolute schedule), plant stepped in between."""
        p, clock = self.plant, time.perf_counter_ns
        t0 = time.monotonic() + 0.05
        for k in range(self.n):
            delay = t0 + k * self.Ts - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            msg = pack_state(DriveState(k, k * self.Ts, p.omega, p.theta, p.i_d, p.i_q,
                                        311.0, self.word))
            self.t_pub[k] = clock()
            self.pub.publish(msg)
            with self.lock:
                u_d, u_q = self.u
            p.step(u_d, u_q, load, self.Ts)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--duration', type=float, default=60.0, help='s of samples (default 60)')
    ap.add_argument('--rate', type=float, default=1000.0, help='state rate [Hz] (default 1000)')
    ap.add_argument('--controller', default='bntsmc_ftdo')
    args = ap.parse_args()
    install = Path(os.environ.get('PMSM_INSTALL_BASE', REPO / 'install'))
    exe = install / 'pmsm_control' / 'lib' / 'pmsm_control' / 'speed_controller'
    if not exe.exists():
        print(f'skipped: {exe} not built (make build)')
        return 0
    n = int(round(args.duration * args.rate))
    baseline = bare_step_us(args.controller)

    tmp = Path(tempfile.mkdtemp(prefix='bench_speed_controller_'))
    env = dict(os.environ, ROS_LOG_DIR=str(tmp), PYTHONUNBUFFERED='1')
    log = open(tmp / 'speed_controller.log', 'wb')
    proc = subprocess.Popen(
        [str(exe), '--ros-args', '-p', f'controller:={args.controller}',
         '-p', f'control_period:={1.0 / args.rate!r}', '-p', 'state_timeout:=1.0'],
        env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node('bench_drive')
    drv = Driver(node, args.rate, n)
    ref_pub = node.create_publisher(Float64, '/speed_ref', SETPOINT_QOS)
    from rclpy.experimental import EventsExecutor
    ex = EventsExecutor()
    ex.add_node(node)
    try:
        deadline = time.monotonic() + 120.0
        while not (drv.pub.get_subscription_count() and node.count_publishers('/drive/command')
                   and ref_pub.get_subscription_count() and drv.diag):
            if time.monotonic() > deadline or proc.poll() is not None:
                print('speed_controller did not come up:\n' + (tmp / 'speed_controller.log')
                      .read_text(errors='replace'))
                return 1
            ex.spin_once(timeout_sec=0.05)
        # Until the node reports the setpoint (a volatile message published while
        # the node's side of the match is still being set up can be missed).
        while drv.diag.get('setpoint') != '50':
            if time.monotonic() > deadline:
                print('speed_controller never took the setpoint')
                return 1
            ref_pub.publish(Float64(data=50.0))
            end = time.monotonic() + 0.2
            while time.monotonic() < end:
                ex.spin_once(timeout_sec=0.01)
        th = threading.Thread(target=drv.publish_loop, args=(0.5,), daemon=True)
        th.start()
        while th.is_alive():
            ex.spin_once(timeout_sec=0.01)
        end = time.monotonic() + 3.0              # last commands, then a report covering them
        while time.monotonic() < end and not int(drv.diag.get('samples', 0)) >= n - 10:
            ex.spin_once(timeout_sec=0.01)
        diag = drv.diag
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
        log.close()

    got = drv.t_rx > 0
    rtt = (drv.t_rx[got] - drv.t_pub[got]) / 1e3
    print(f'speed_controller, {args.controller}, {args.rate:g} Hz for {args.duration:g} s: '
          f'{n} states, {int((~got).sum())} without a command, node seq gaps '
          f'{diag.get("seq_gaps", "?")}, final speed {drv.plant.omega:.2f} rad/s (setpoint 50)')
    print(f'{"":44s}{"p50 [us]":>10s}{"p99 [us]":>10s}{"max [us]":>10s}')
    rows = [('in node: state received -> command published',
             diag.get('loop_time_total_p50_us'), diag.get('loop_time_total_p99_us'), None),
            ('round trip: driver -> node -> driver', pct(rtt, 50), pct(rtt, 99),
             float(rtt.max()) if len(rtt) else float('nan')),
            ('control step in the node (shaper + step)', diag.get('step_time_total_p50_us'),
             diag.get('step_time_total_p99_us'), None),
            ('baseline: bare Controller.step, no ROS', pct(baseline, 50), pct(baseline, 99),
             float(baseline.max()))]
    for name, p50, p99, mx in rows:
        f = [float(v) if v is not None else float('nan') for v in (p50, p99, mx)]
        print(f'{name:44s}' + ''.join(f'{v:10.1f}' if v == v else f'{"-":>10s}' for v in f))
    print('(node figures: 1 us histogram bins since start; machine load moves all rows)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
