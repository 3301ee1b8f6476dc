#!/usr/bin/env python3
"""The soak's figures: a 10-minute seeded soak of the real nodes (docs/soak.md).

    tools/run-local .venv/bin/python benchmarks/bench_soak.py [--minutes 10] [--seed 7]
        [--layout separate|stack]

Runs the installed ``soak`` and prints its figures: faults injected by kind, checks
made, violations, and the recovery time (fault cleared -> speed back in band) per
kind beside the baseline measured in the same run, the settling after a setpoint
change of the scenario that no fault touched (ratios hold on a loaded machine, the
absolute times do not). Exit status: the soak's (1 on any violation).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument('--minutes', type=float, default=10.0)
    p.add_argument('--seed', type=int, default=7)
    p.add_argument('--layout', default='separate')
    args = p.parse_args()
    root = Path(__file__).resolve().parent.parent
    exe = root / 'install' / 'pmsm_control' / 'lib' / 'pmsm_control' / 'soak'
    out = Path(tempfile.mkdtemp(prefix='bench_soak-'))
    print(f'load average before: {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs')
    r = subprocess.run([str(exe), '--minutes', str(args.minutes), '--seed', str(args.seed),
                        '--layout', args.layout, '--out', str(out / 'soak')])
    doc = json.loads((out / 'soak' / 'report.json').read_text())
    base = next(iter(doc['baseline'].values()), {}).get('p50_s')
    print(f"\nsoak {doc['verdict']}: {doc['faults_injected']} faults in {args.minutes:g} min "
          f"(seed {args.seed}, {args.layout}), {sum(doc['checks'].values())} checks, "
          f"{len(doc['violations'])} violations; wall {doc['wall_s']:.0f} s; "
          f"load average after: {os.getloadavg()[0]:.1f}")
    print('baseline (setpoint change, no fault): ' + (
        f'p50 {base:.3f} s' if base is not None else
        'none: every setpoint change of this run met a fault or its recovery'))
    print('| kind | injected | p50 [s] | p99 [s] | max [s] | p50 / baseline |')
    print('|---|---|---|---|---|---|')
    for kind, n in doc['faults_by_kind'].items():
        rec = doc['recovery'].get(kind, {})
        f = (lambda x: '-' if x is None else f'{x:.3f}')
        ratio = '-' if not base or rec.get('p50_s') is None else f"{rec['p50_s'] / base:.1f}x"
        print(f"| {kind} | {n} | {f(rec.get('p50_s'))} | {f(rec.get('p99_s'))} | "
              f"{f(rec.get('max_s'))} | {ratio} |")
    for v in doc['violations'][:20]:
        print('violation:', v)
    print(f'report: {out / "soak" / "report.md"}')
    return r.returncode


if __name__ == '__main__':
    sys.exit(main())
