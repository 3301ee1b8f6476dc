#!/usr/bin/env python3
"""Cost of the real drive (model/drive.py) in the offline simulator, against the ideal
drive measured in the same run.

1. One control period: the compiled scalar loop (experiments/simulate.py) on a 2 s
   step to 600 r/min under 0.5 N m, BNTSMC+FTDO and PI, at the paper's 0.1 ms (one
   PWM period per control period) and at the drive's 1 ms (ten), with the ideal drive
   and with config/drives/servo_2500.yaml. CPU time of the process (less disturbed by
   the other users of a shared machine than wall time), best of ``--repeats``
   interleaved runs (the loops are compiled first), in ns per period. Target:
   realistic <= 2x ideal.
2. The paper suite (13 scenarios x 5 laws at 0.1 ms, the paper's gains), the way
   ``experiment`` runs it (simulation, metrics, run status; tables only), in this
   process after a warm-up run of each: wall and CPU time of ``--drive ideal`` and of
   ``--drive servo_2500``, best of two interleaved runs. Target: realistic <= 2x ideal.

usage: bench_drive.py [--repeats N]
"""
from __future__ import annotations

try:                     # installed (make bench sources the colcon install) or from the source tree
    import pmsm_control  # noqa: F401
except ImportError:
    import sys as _sys
    from pathlib import Path as _Path
    _sys.path.insert(0, str(_Path(__file__).resolve().parents[1]))

import argparse
import contextlib
import io
import time


def period_costs(repeats: int) -> list[tuple]:
    from pmsm_control.control.registry import make_controller
    from pmsm_control.experiments.scenario import Piecewise, Scenario
    from pmsm_control.experiments.simulate import simulate
    from pmsm_control.model.drive import IDEAL, named_profile
    from pmsm_control.model.params import DriveLimits, MotorParams

    motor, limits = MotorParams(), DriveLimits()
    servo = named_profile('servo_2500')
    rows = []
    for Ts in (1e-4, 1e-3):
        sc = Scenario('bench', 2.0, Ts, Piecewise.constant(62.831853), Piecewise.constant(0.5))
        for law in ('bntsmc_ftdo', 'pi'):
            ctrl = make_controller(law, None, motor, limits, Ts)
            profiles = {'ideal': IDEAL, 'servo_2500': servo}
            best = dict.fromkeys(profiles, float('inf'))
            for prof in profiles.values():
                simulate(sc, ctrl, motor, limits, 0.03, drive=prof)       # compile / load
            for _ in range(repeats):            # interleaved: both see the same machine
                for name, prof in profiles.items():
                    t0 = time.process_time()
                    simulate(sc, ctrl, motor, limits, 0.03, drive=prof)
                    best[name] = min(best[name], (time.process_time() - t0) / sc.steps)
            rows.append((Ts, law, best['ideal'], best['servo_2500']))
    return rows


def suite(drive: str) -> tuple[float, float]:
    """(wall, CPU) seconds of the paper suite with ``drive``."""
    from pmsm_control.experiments import cli
    out = io.StringIO()
    t0, c0 = time.perf_counter(), time.process_time()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        cli.main(['--gains', 'paper', '--drive', drive])
    return time.perf_counter() - t0, time.process_time() - c0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--repeats', type=int, default=5)
    args = p.parse_args()
    print('bench_drive: one control period, scalar loop, 2 s at 600 r/min under 0.5 N m')
    print(f'{"Ts":>7}  {"law":12}  {"ideal ns":>9}  {"servo ns":>9}  ratio (target <= 2), CPU')
    for Ts, law, ideal, real in period_costs(args.repeats):
        print(f'{Ts * 1e3:5.1f}ms  {law:12}  {ideal * 1e9:9.0f}  {real * 1e9:9.0f}  '
              f'{real / ideal:.2f}')
    drives = ('ideal', 'servo_2500')
    for drive in drives:
        suite(drive)                                  # compile/load the loops, warm caches
    best = {d: (float('inf'), float('inf')) for d in drives}
    for _ in range(2):
        for d in drives:
            w, c = suite(d)
            best[d] = (min(best[d][0], w), min(best[d][1], c))
    print('paper suite (65 runs, 4.3 M periods at 0.1 ms, simulation + metrics + status), '
          'best of 2, warm')
    for d in drives:
        print(f'  --drive {d:11s}  {best[d][0]:6.2f} s wall  {best[d][1]:6.2f} s CPU')
    print(f'  ratio servo_2500 / ideal: wall {best["servo_2500"][0] / best["ideal"][0]:.2f}, '
          f'CPU {best["servo_2500"][1] / best["ideal"][1]:.2f} (target <= 2)')


if __name__ == '__main__':
    main()
