#!/usr/bin/env python3
"""Figures of the closed loop of the real nodes (closed_loop), beside a same-run baseline.

    tools/run-local .venv/bin/python benchmarks/bench_closed_loop.py [--duration 60]
        [--lockstep-duration 5] [--skip-realtime] [--skip-lockstep]

One invocation measures, in this order and on this machine:

1. baselines: a bare python-can-remote frame round trip between two processes (this
   one sends an 8-byte frame, an echo process sends it back), p50/p99, and the
   round trips per second back to back: the floor under the remote figures; and a
   bare 1 kHz deadline loop (a child process doing nothing but sleep to the next
   millisecond, SCHED_FIFO 50 where permitted, on the CPU drive_stack gets) for as
   long as the real-time run: its late wake-ups are the floor under the missed
   cycles, what the machine itself gives a Python thread;
2. real time: closed_loop --mode realtime for ``--duration`` s at 1 kHz, the main
   job's default wiring (drive_stack: the three nodes in one process on python-can's
   virtual bus, pinned to one CPU, SCHED_FIFO 50 for the inverter clock and the CAN
   reader, motor_sim apply_at next_period with the controller's predictor): missed
   cycles of motor_sim's deadline clock (target 0), wake-up lateness, and the
   feedback-to-command latency measured at motor_sim (feedback frames sent ->
   answering DriveCommand received, target p99 <= 1 ms); the CAN bus load it put on
   the bus (frames counted by motor_sim, worst-case stuffing, 1 Mbit/s) beside the
   DBC's nominal load (protocol.bus_load); the missed cycles as a ratio to the bare
   loop's late wake-ups; ``--compare-record``: a second run with closed_loop's
   recorder (in real time: the controller's ~/observed batches, the setpoints, the
   true state, diagnostics); ``--compare-auto``: one with ``delay_compensation:
   auto``, its speed error and trips beside the fixed predictor's;
3. lockstep: closed_loop --mode lockstep for ``--lockstep-duration`` simulated s:
   periods per second through the full path (motor_sim -> CAN -> drive_bridge ->
   speed_controller -> drive_bridge -> CAN -> motor_sim, every loop topic published;
   target >= 2000), and the feedback -> command latency at motor_sim, for the
   default wiring (the bridge calls the controller's loop core directly) and, as
   baselines in the same run, the same process with loop messages on the
   intra-process path (--loop messages: how drive_stack wired the loop before the
   core; target: the default >= 2x it), the same two unpinned (--cpu none: on a
   machine whose other work shares the pinned CPU, the pinned figures say more about
   that work than about the loop), one process per node over python-can-remote
   (--transport remote), and the default wiring on the wall clock (--sim-clock off:
   no /clock, no use_sim_time), whose ratio to the default is what simulated time
   costs the loop.

Absolute times depend on the machine and its load (the figures say how loaded it
was); the ratios to the baseline are what carries over.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from pmsm_control.drive_can.bus import close_bus, open_bus  # noqa: E402
from pmsm_control.drive_can.bus_load import frame_bits  # noqa: E402
from pmsm_control.drive_can.protocol import DriveProtocol  # noqa: E402
from pmsm_control.bringup.processes import Bringup, child_env, executable_dir  # noqa: E402

ECHO = '''
import sys, can
bus = can.Bus(interface="remote", channel=sys.argv[1])
print("ready", flush=True)
while True:
    m = bus.recv(1.0)
    if m is not None:
        if m.arbitration_id == 0x7FF:
            break
        bus.send(can.Message(arbitration_id=m.arbitration_id + 1, data=m.data,
                             is_extended_id=False))
bus.shutdown()
'''


def baseline(tmp: Path, n: int = 3000) -> dict:
    """Round trip of one frame through the python-can-remote server and an echo process."""
    import can
    with Bringup(tmp / 'baseline', child_env()) as b:
        url = b.start_can_server()
        echo = subprocess.Popen([sys.executable, '-c', ECHO, url], stdout=subprocess.PIPE,
                                text=True, env=child_env())
        try:
            echo.stdout.readline()
            bus = open_bus('remote', url)
            msg = can.Message(arbitration_id=0x100, data=bytes(8), is_extended_id=False)
            rtt = []
            for _ in range(200):                          # warm-up
                bus.send(msg)
                bus.recv(2.0)
            t_all = time.perf_counter()
            for _ in range(n):
                t0 = time.perf_counter()
                bus.send(msg)
                if bus.recv(2.0) is None:
                    raise RuntimeError('echo did not answer')
                rtt.append(time.perf_counter() - t0)
            t_all = time.perf_counter() - t_all
            bus.send(can.Message(arbitration_id=0x7FF, data=b'', is_extended_id=False))
            close_bus(bus)
        finally:
            echo.wait(10)
    r = np.asarray(rtt)
    return {'rtt_p50_ms': 1e3 * np.percentile(r, 50), 'rtt_p99_ms': 1e3 * np.percentile(r, 99),
            'round_trips_per_s': n / t_all}


DEADLINE_LOOP = """
import os, sys, time
from pmsm_control.realtime import default_cpu, pin_process, set_thread_priority
cpu = default_cpu()
if cpu is not None:
    pin_process(cpu)
refused = set_thread_priority(50)
n = int(sys.argv[1])
late = []
nxt = time.monotonic()
for _ in range(n):
    nxt += 1e-3
    d = nxt - time.monotonic()
    if d > 0:
        time.sleep(d)
    late.append(time.monotonic() - nxt)
late.sort()
print(sum(1 for x in late if x > 1e-3), late[n // 2], late[int(0.99 * n)], late[-1],
      'normal' if refused else 'fifo')
"""


def deadline_loop(duration: float) -> dict:
    """The bare 1 kHz deadline loop of the module docstring, in a child process."""
    r = subprocess.run([sys.executable, '-c', DEADLINE_LOOP, str(int(duration * 1000))],
                       capture_output=True, text=True, env=child_env(), timeout=duration * 3 + 60)
    if r.returncode != 0:
        raise SystemExit(f'deadline loop failed: {r.stderr.strip()[-500:]}')
    missed, p50, p99, worst, policy = r.stdout.split()
    return {'late_over_1ms': int(missed), 'p50_ms': 1e3 * float(p50), 'p99_ms': 1e3 * float(p99),
            'max_ms': 1e3 * float(worst),
            'policy': 'SCHED_FIFO 50' if policy == 'fifo' else 'normal scheduling'}


def closed_loop(tmp: Path, mode: str, duration: float, name: str, *extra: str,
                record: bool = False) -> dict:
    """One closed_loop run of a constant-speed scenario with a load step; its report
    (``record``: with its mcap_recorder, else ``--no-record``)."""
    scen = tmp / f'{name}.yaml'
    scen.write_text(
        'defaults: {control_period: 1.0e-3}\nscenarios:\n'
        f'  - name: {name}\n    duration: {duration}\n'
        '    speed_ref: [[0.0, 62.831853]]\n'
        f'    load_torque: [[0.0, 0.5], [{duration / 2:g}, 1.5]]\n')
    out = tmp / name
    t0 = time.perf_counter()
    r = subprocess.run([str(executable_dir() / 'closed_loop'), '--scenarios', str(scen),
                        '--scenario', name, '--mode', mode, '--out', str(out),
                        *([] if record else ['--no-record']), '--stall-timeout', '60', *extra],
                       capture_output=True, text=True, env=child_env(),
                       timeout=duration * 20 + 300)
    if r.returncode != 0:
        raise SystemExit(f'closed_loop {mode} failed: {r.stderr.strip()[-500:]}')
    doc = json.loads((out / 'report.json').read_text())
    doc['bench_wall_s'] = time.perf_counter() - t0
    return doc


def speed_error(trace: Path, duration: float) -> tuple[float, float]:
    """(RMS, max) of speed - speed_ref [rad/s] after 2 s, without the 0.5 s after the
    load step at duration / 2."""
    data = np.genfromtxt(trace, delimiter=',', names=True)
    t, e = data['t'], data['speed'] - data['speed_ref']
    keep = (t > 2.0) & ~((t >= duration / 2) & (t < duration / 2 + 0.5))
    return float(np.sqrt(np.mean(e[keep] ** 2))), float(np.max(np.abs(e[keep])))


def _ratio(n: int, floor: int) -> str:
    return f'{n / floor:.1f} x' if floor else ('1.0 x' if n == 0 else 'inf x')


def bus_load(stats: dict, proto: DriveProtocol, bitrate: float = 1e6) -> float:
    """Measured load: frames motor_sim sent and received over its running time."""
    wall = stats['wall_s']
    bits = (stats['periods'] * (frame_bits(proto.length(proto.motion_id)) +
                                frame_bits(proto.length(proto.current_id))) +
            stats['status_frames'] * frame_bits(proto.length(proto.status_id)) +
            stats['commands'] * frame_bits(proto.length(proto.command_id)))
    return bits / wall / bitrate


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--duration', type=float, default=60.0, help='real-time run [s] (default 60)')
    p.add_argument('--lockstep-duration', type=float, default=5.0,
                   help='simulated s of the lockstep run (default 5)')
    p.add_argument('--skip-realtime', action='store_true')
    p.add_argument('--skip-lockstep', action='store_true')
    p.add_argument('--keep', type=Path, help='keep the runs (reports, logs) in this new directory')
    p.add_argument('--compare-record', action='store_true',
                   help="real time: a second run with closed_loop's recorder on (in real time "
                        'it records the batched and occasional topics only)')
    p.add_argument('--compare-auto', action='store_true',
                   help='real time: a second run with delay_compensation auto beside the fixed '
                        "predictor's: speed error and trips under the misses that remain")
    args = p.parse_args()
    proto = DriveProtocol()
    print(f'load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs')
    with tempfile.TemporaryDirectory(prefix='bench_closed_loop-') as d:
        tmp = Path(d)
        if args.keep:
            args.keep.mkdir(parents=True)
            tmp = args.keep
        base = baseline(tmp)
        print(f"baseline  python-can-remote frame round trip (2 processes): p50 "
              f"{base['rtt_p50_ms']:.3f} ms, p99 {base['rtt_p99_ms']:.3f} ms, "
              f"{base['round_trips_per_s']:.0f} round trips/s")
        nominal = proto.bus_load(1e6)
        print(f'bus load  nominal (DBC cycle times, worst-case stuffing, 1 Mbit/s): '
              f'{100 * nominal:.1f} %')
        if not args.skip_realtime:
            floor = deadline_loop(args.duration)
            print(f"baseline  bare 1 kHz deadline loop ({floor['policy']}), {args.duration:g} s: "
                  f"wake-ups > 1 ms late {floor['late_over_1ms']}, lateness p50 "
                  f"{floor['p50_ms']:.3f} ms p99 {floor['p99_ms']:.3f} ms max "
                  f"{floor['max_ms']:.3f} ms: the machine's floor under the missed cycles")
            rt = closed_loop(tmp, 'realtime', args.duration, 'bench_realtime')
            s = rt['motor_sim']
            print(f"realtime  {s['periods']} periods in {s['wall_s']:.1f} s: missed cycles "
                  f"{s['missed']} (target 0), lateness p50 {1e3 * s['lateness_p50_s']:.3f} ms "
                  f"p99 {1e3 * s['lateness_p99_s']:.3f} ms max {1e3 * s['lateness_max_s']:.3f} ms")
            if 'send_lateness_p99_s' in s:
                print(f"realtime  feedback on the bus after its deadline: p99 "
                      f"{1e3 * s['send_lateness_p99_s']:.3f} ms, max "
                      f"{1e3 * s['send_lateness_max_s']:.3f} ms")
            print(f"realtime  missed / the bare loop's late wake-ups: {s['missed']} / "
                  f"{floor['late_over_1ms']} = {_ratio(s['missed'], floor['late_over_1ms'])} "
                  f"(target <= 1.2 x the floor + a handful)")
            print(f"realtime  feedback -> command latency at motor_sim: p50 "
                  f"{1e3 * s['latency_p50_s']:.3f} ms, p99 {1e3 * s['latency_p99_s']:.3f} ms "
                  f"(target p99 <= 1 ms), max {1e3 * s['latency_max_s']:.3f} ms; "
                  f"{s['latency_n']} of {s['periods']} samples answered; p50 = "
                  f"{s['latency_p50_s'] / (base['rtt_p50_ms'] / 1e3):.1f} x baseline round trip")
            print(f"realtime  drive state at the end {s['state']}, faults "
                  f"{','.join(s['faults']) or 'none'}, trips {s['trips']}")
            print(f'realtime  measured bus load: {100 * bus_load(s, proto):.1f} %')
            if args.compare_record:
                rec = closed_loop(tmp, 'realtime', args.duration, 'bench_realtime_recorded',
                                  record=True)
                m = rec['motor_sim']
                print(f"realtime  with the recorder: missed {m['missed']} "
                      f"({_ratio(m['missed'], floor['late_over_1ms'])} the floor; without it "
                      f"{s['missed']}), latency p99 {1e3 * m['latency_p99_s']:.3f} ms, trips "
                      f"{m['trips']}; log {rec['files'].get('MCAP log', 'none')}")
            if args.compare_auto:
                for label, doc in (('fixed predictor (true)', rt),
                                   ('auto', closed_loop(tmp, 'realtime', args.duration,
                                                        'bench_realtime_auto',
                                                        '--delay-compensation', 'auto'))):
                    e = speed_error(Path(doc['files']['trace']), args.duration)
                    m = doc['motor_sim']
                    print(f"realtime  {label}: missed {m['missed']}, speed error RMS "
                          f"{e[0]:.4f} rad/s, worst {e[1]:.3f} rad/s (after the first 2 s, "
                          f"load step excluded), trips {m['trips']}, status "
                          f"{doc['status']['closed_loop']['status'] if isinstance(doc.get('status'), dict) and 'closed_loop' in doc['status'] else doc.get('status')}")
        if not args.skip_lockstep:
            rates = {}
            # lockstep's default wiring is unpinned (--cpu auto pins in real time only)
            from pmsm_control.realtime import default_cpu
            cpu = str(default_cpu() if default_cpu() is not None else 0)
            for label, extra in (('drive_stack, unpinned (default)', ()),
                                 ('drive_stack, unpinned, loop messages (baseline)',
                                  ('--loop', 'messages')),
                                 ('drive_stack, pinned', ('--cpu', cpu)),
                                 ('drive_stack, pinned, loop messages (baseline)',
                                  ('--cpu', cpu, '--loop', 'messages')),
                                 ('one process per node, python-can-remote',
                                  ('--transport', 'remote')),
                                 ('drive_stack, unpinned, /clock off (baseline)',
                                  ('--sim-clock', 'off'))):
                name = 'bench_lockstep_' + str(len(rates))
                ls = closed_loop(tmp, 'lockstep', args.lockstep_duration, name, *extra)
                s = ls['motor_sim']
                rates[label] = s['periods_per_s']
                print(f"lockstep  {label}: {s['periods']} periods in {s['wall_s']:.2f} s: "
                      f"{s['periods_per_s']:.0f} periods/s through the full path"
                      + (' (target >= 2000)' if not extra else ''))
                print(f"lockstep    feedback -> command latency p50 "
                      f"{1e3 * s['latency_p50_s']:.3f} ms, p99 {1e3 * s['latency_p99_s']:.3f} ms; "
                      f"resends {s['resends']}, periods without an answer {s['unanswered']}; "
                      f"speed vs offline RMS {ls['comparison']['speed_rms']:.2g} rad/s")
            first = next(iter(rates.values()))
            print('lockstep  default wiring = ' + ', '.join(
                f'{first / r:.1f} x {label}' for label, r in list(rates.items())[1:]))
            r = list(rates.values())
            print(f'lockstep  direct loop / loop messages: unpinned {r[0] / r[1]:.2f} x, '
                  f'pinned {r[2] / r[3]:.2f} x (target >= 2)')
            print(f'lockstep  simulated time / wall clock (/clock on vs off, unpinned): '
                  f'{r[0] / r[5]:.2f} x (the price of /clock; 1 = none)')
    print(f'load average after: {os.getloadavg()[0]:.2f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
