#!/usr/bin/env python3
"""Figures of ``delay_compensation: auto`` against the fixed predictor, as in docs/control.md.

    tools/run-local .venv/bin/python benchmarks/applied_figures.py [--seeds 8] [--no-nodes]
        [--png docs/applied_command.png]

BNTSMC+FTDO with the node's default (1 ms) gains, 600 r/min, 3 N m applied at 0.6 s
and removed at 1.1 s, 1.6 s, lockstep. Three drives: no delay (motor_sim apply_at
next_pwm), one period (next_period), and each with 5 % of latches missed
(latch_miss 0.05: a command applied twice, its successor one period late). For each
the predictor off (false), fixed (true) and auto, with: load dip [rad/s], steady
speed error RMS and i_q ripple RMS after 1.4 s, the worst speed error after 1.3 s,
tripped or not.

1. The in-process lockstep (experiments/lockstep_drive.py: the real Inverter and
   SpeedLoop, no bus), means over ``--seeds`` miss seeds. Simulated figures: the same
   on every machine.
2. The real nodes (closed_loop lockstep: motor_sim, drive_bridge and
   speed_controller in drive_stack, CAN frames through the DBC), one seed, from each
   run's trace.csv. Lockstep is deterministic, so these too do not depend on the load.
"""
from __future__ import annotations

import argparse
import csv
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pmsm_control.experiments.lockstep_drive import REF, figures, run  # noqa: E402

DRIVES = [('no delay', 'next_pwm', 0.0), ('no delay, 5 % misses', 'next_pwm', 0.05),
          ('one period', 'next_period', 0.0), ('one period, 5 % misses', 'next_period', 0.05)]
MODES = ('false', 'true', 'auto')
KEYS = ('dip', 'speed_error_rms', 'iq_ripple_rms', 'speed_error_max')


def row(name, mode, f, trips):
    return (f'| {name} | {mode} | {f["dip"]:.3f} | {f["speed_error_rms"]:.4f} | '
            f'{f["iq_ripple_rms"]:.4f} | {f["speed_error_max"]:.3f} | {trips} |')


HEADER = ('| drive | predictor | load dip [rad/s] | speed error RMS [rad/s] | i_q ripple RMS [A] '
          '| worst error after 1.3 s [rad/s] | tripped |\n|---|---|---|---|---|---|---|')


def in_process(seeds: int) -> dict:
    print(f'## In-process lockstep (real Inverter + SpeedLoop), mean of {seeds} miss seeds\n')
    print(HEADER)
    out = {}
    for name, apply_at, miss in DRIVES:
        for mode in MODES:
            rs = [figures(run(mode, apply_at=apply_at, latch_miss=miss, seed=s)[0])
                  for s in (range(1, seeds + 1) if miss else [1])]
            f = {k: float(np.mean([r[k] for r in rs])) for k in KEYS}
            trips = sum(r['tripped'] for r in rs)
            out[(name, mode)] = f
            print(row(name, mode, f, f'{trips} of {len(rs)}'))
    return out


def nodes(png: Path | None) -> None:
    print('\n## The real nodes (closed_loop lockstep, drive_stack, CAN through the DBC), '
          'miss seed 3\n')
    print(HEADER)
    exe = ROOT / 'install' / 'pmsm_control' / 'lib' / 'pmsm_control' / 'closed_loop'
    traces = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, apply_at, miss in DRIVES:
            scenario = 'load_step_600_delayed' if apply_at == 'next_period' else 'load_step_600'
            for mode in MODES:
                out = Path(tmp) / f'{apply_at}-{miss}-{mode}'
                cmd = [str(exe), '--scenario', scenario, '--delay-compensation', mode,
                       '--latch-miss', str(miss), '--latch-miss-seed', '3', '--no-record',
                       '--out', str(out)]
                res = subprocess.run([str(ROOT / 'tools' / 'run-local'), *cmd],
                                     capture_output=True, text=True)
                if res.returncode not in (0, 1):
                    print(f'| {name} | {mode} | run failed: {res.stderr.strip()[-200:]} |')
                    continue
                with open(out / 'trace.csv') as fh:
                    rd = csv.DictReader(fh)
                    cols = {k: [] for k in ('t', 'speed', 'i_q')}
                    for r in rd:
                        for k in cols:
                            cols[k].append(float(r[k]))
                t, w, iq = (np.array(cols[k]) for k in ('t', 'speed', 'i_q'))
                rows = np.column_stack([t, w, iq, np.zeros_like(t)])
                f = figures(rows)
                traces[(name, mode)] = (t, w, iq)
                print(row(name, mode, f, 'yes' if 'tripped' in res.stdout else 'no'))
    if png is not None and traces:
        plot(traces, png)


def plot(traces, png: Path) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 2, figsize=(11, 6), sharex=True)
    for col, name in enumerate(('no delay', 'one period, 5 % misses')):
        for mode, style in (('true', '-'), ('auto', '--')):
            if (name, mode) not in traces:
                continue
            t, w, iq = traces[(name, mode)]
            label = {'true': 'fixed predictor (true)', 'auto': 'auto'}[mode]
            axes[0, col].plot(t, w - REF, style, lw=0.8, label=label)
            axes[1, col].plot(t, iq, style, lw=0.8, label=label)
        axes[0, col].set_title(f'drive: {name}')
        axes[0, col].set_ylabel('speed error [rad/s]')
        axes[0, col].set_ylim(-1.0, 1.0)
        axes[1, col].set_ylabel('i_q [A]')
        axes[1, col].set_xlabel('t [s]')
        axes[0, col].legend(loc='lower right', fontsize=8)
    fig.suptitle('BNTSMC+FTDO, real nodes in lockstep, 3 N m from 0.6 to 1.1 s')
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    print(f'\nfigure: {png}')


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--seeds', type=int, default=8)
    p.add_argument('--no-nodes', action='store_true', help='only the in-process figures')
    p.add_argument('--png', type=Path, help='write the figure of the node runs here')
    args = p.parse_args()
    in_process(args.seeds)
    if not args.no_nodes:
        nodes(args.png)
    return 0


if __name__ == '__main__':
    sys.exit(main())
