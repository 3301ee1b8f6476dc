#!/usr/bin/env python3
"""Identification accuracy per parameter and the simulated duration of the run.

    .venv/bin/python benchmarks/bench_identify.py [--seeds 1,2,3]

Runs identify's session (pmsm_control/identify) in lockstep against the simulated
drive with a true plant it does not know, and prints per case the error of each
identified value against the true plant (the baseline: the plant itself), the drive
time of the run, and its wall time beside a baseline measured in the same run: the
same drive stepped the same number of samples with zero voltage (what the plant and
drive model cost without the identification). Cases: the ideal profile on the
paper's motor, on it with plant scales (+-30 % R_s, L, Phi; J x2) and on the IPM
motor; the realistic servo_2500 profile with each noise seed.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pmsm_control.drive_interface import DriveCommand  # noqa: E402
from pmsm_control.identify.session import PARAMS, IdentifyOptions  # noqa: E402
from pmsm_control.identify.simdrive import SimDrive, identify_offline  # noqa: E402
from pmsm_control.model.drive import IDEAL, named_profile, resolve  # noqa: E402
from pmsm_control.model.params import load_motor_file  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def bare(motor, limits, profile, n: int) -> float:
    d = SimDrive(motor, limits, profile)
    t0 = time.perf_counter()
    for _ in range(n):
        fb = d.feedback()
        d.apply(DriveCommand(fb.seq, fb.stamp, 0.0, 0.0, True))
    return time.perf_counter() - t0


def case(label, motor, limits, profile, coulomb=0.0):
    o = IdentifyOptions(n_p=motor.n_p, i_max=6.0, speed_max=100.0, i_trip=limits.i_trip)
    identify_offline(motor, limits, o, profile, max_seconds=0.2)        # compile, warm
    t0 = time.perf_counter()
    s, _ = identify_offline(motor, limits, o, profile)
    wall = time.perf_counter() - t0
    n = s.k + 1
    base = bare(motor, limits, profile, n)
    cells = []
    for p in PARAMS:
        e = s.result.estimates.get(p)
        true = getattr(motor, p)
        if e is None:
            cells.append('-')
        elif true:
            cells.append(f'{100 * (e.value / true - 1):+.3f} %')
        else:
            cells.append(f'{e.value:.2g} (0)')
    T_c = s.result.extras.get('T_c')
    cells.append(f'{T_c.value:.4f} ({coulomb:g})' if T_c else '-')
    status = 'ok' if s.ok else f'ABORTED {s.result.error}'
    print(f'| {label} | ' + ' | '.join(cells) + f' | {s.k * o.Ts:.2f} s | {wall:.2f} s | '
          f'{base:.2f} s | {wall / base:.2f}x | {status} |', flush=True)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument('--seeds', default='1,2,3')
    args = ap.parse_args()
    paper, lim = load_motor_file(REPO / 'config' / 'motor.yaml')
    ipm, ipm_lim = load_motor_file(REPO / 'config' / 'motors' / 'abb_2p2kw_ipm.yaml')
    print('| case | ' + ' | '.join(PARAMS) + ' | T_c N m (true) | drive time | wall | '
          'bare drive wall | ratio | status |')
    print('|---' * (len(PARAMS) + 7) + '|')
    case('ideal, paper motor', paper, lim, IDEAL)
    case('ideal, R+30 L-30 Phi+30 Jx2', paper.scaled(R_s=1.3, L=0.7, Phi=1.3, J=2.0), lim, IDEAL)
    case('ideal, R-30 L+30 Phi-30 Jx2', paper.scaled(R_s=0.7, L=1.3, Phi=0.7, J=2.0), lim, IDEAL)
    case('ideal, IPM motor', ipm, ipm_lim, IDEAL)
    servo = named_profile('servo_2500')
    for seed in [int(x) for x in args.seeds.split(',') if x.strip()]:
        prof = resolve({'profile': 'servo_2500', 'seed': seed})
        case(f'servo_2500 seed {seed}, paper motor', paper, lim, prof, servo.mechanics.coulomb)
    return 0


if __name__ == '__main__':
    sys.exit(main())
