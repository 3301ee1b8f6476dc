#!/usr/bin/env python3
"""Lockstep throughput per axis of the two-axis demo against the one-axis run, same run.

    tools/run-local .venv/bin/python benchmarks/bench_axes.py [--rounds 3]

Each round runs, back to back on this machine:

- the baseline: ``closed_loop --axes 1 --bus remote`` (load_step_600, recorded): one
  axis, the same per-axis wiring as the demo (one drive_stack process with motor_sim,
  drive_bridge and speed_controller, its recorder) on a python-can-remote bus;
- the demo: ``closed_loop --axes 2`` (``make demo ARGS="--axes 2"``: load_step_600 in
  /axis0, load_step_300 in /axis1, both recorded) on one bus.

It prints the periods per second of each axis (closed_loop's report: samples over the
wall time of the scenario), their ratio to the baseline of the same round, and the
two axes' sum against the baseline (total simulated periods per wall second). The
two axes share this machine's CPUs and the one bus server, which relays every frame
to every client: each axis's processes also receive the other axis's frames. The
median over rounds is the figure; the load average is printed (the ratios hold, the
absolute numbers do not).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from pmsm_control.bringup.processes import child_env, executable_dir


def run(out: Path, *args: str) -> list[float]:
    """closed_loop with ``args``; periods/s of each axis from its report."""
    env = child_env({'ROS_LOG_DIR': str(out.parent / 'ros_log')})
    r = subprocess.run([str(executable_dir() / 'closed_loop'), *args, '--out', str(out)],
                       env=env, capture_output=True, text=True, timeout=900)
    if r.returncode != 0:
        raise SystemExit(f'closed_loop {" ".join(args)} failed: {r.stderr.strip()[-800:]}')
    summary = out / 'report.json'
    doc = json.loads(summary.read_text())
    if 'axes' in doc:
        if any(a['status'] != 'ok' for a in doc['axes']):
            raise SystemExit(f'an axis did not run ok: {doc["axes"]}')
        return [a['periods_per_s'] for a in doc['axes']]
    return [doc['periods_per_s']]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--rounds', type=int, default=3)
    args = p.parse_args()
    print(f'load average before: {" ".join(f"{x:.2f}" for x in os.getloadavg())} '
          f'({os.cpu_count()} CPUs)')
    rows = []
    with tempfile.TemporaryDirectory(prefix='bench_axes-') as d:
        for i in range(args.rounds):
            (one,) = run(Path(d) / f'one{i}', '--axes', '1', '--bus', 'remote',
                         '--scenario', 'load_step_600')
            two = run(Path(d) / f'two{i}', '--axes', '2')
            rows.append((one, *two))
            print(f'round {i + 1}: one axis {one:.0f} periods/s; two axes: /axis0 '
                  f'{two[0]:.0f} ({two[0] / one:.2f}x), /axis1 {two[1]:.0f} '
                  f'({two[1] / one:.2f}x), sum {sum(two):.0f} ({sum(two) / one:.2f}x)',
                  flush=True)
    med = [statistics.median(col) for col in zip(*rows)]
    ratios = [statistics.median(r[k] / r[0] for r in rows) for k in (1, 2)]
    total = statistics.median((r[1] + r[2]) / r[0] for r in rows)
    print(f'median of {len(rows)} rounds: one axis {med[0]:.0f} periods/s; per axis of two: '
          f'/axis0 {med[1]:.0f} ({ratios[0]:.2f}x), /axis1 {med[2]:.0f} ({ratios[1]:.2f}x); '
          f'both together {total:.2f}x the one axis')
    print(f'load average after: {" ".join(f"{x:.2f}" for x in os.getloadavg())}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
