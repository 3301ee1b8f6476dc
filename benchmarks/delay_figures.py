#!/usr/bin/env python3
"""Figures of the computation delay and its compensation, as reported in docs/control.md.

    .venv/bin/python benchmarks/delay_figures.py [--calls 20000] [--repeats 9]

Offline simulator (experiments/simulate.py), Ts = 1 ms, shaped step (tau = 30 ms) to
600 r/min with 0.5 N m, +1 N m at 0.6 s, back to 0.5 N m at 0.9 s, 1.2 s. For
BNTSMC+FTDO with the paper's gains and with the 1 ms gains (k2 = 800, k4 = 900), on
the nominal plant and with the plant's L and Phi +/-30 %, one row per timing:

    delay 0, no predictor  (the undelayed reference, DESIGN.md's offline timing)
    delay 1, no predictor  (a real inverter, law as designed)
    delay 1, predictor     (delay_compensation: true)
    delay 0, predictor     (the predictor on an undelayed drive: the wrong setting)

with the speed at the end, the speed range after 0.3 s, the i_q ripple before the
load step and the metrics of experiments/metrics.py. Then the same four timings for
the other laws at a period where they work undelayed. These are simulated figures,
the same on every machine. Last, the cost of Controller.step with and without the
predictor, measured in the same run (ratios carry over, absolute times do not).
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pmsm_control.control.base import Measurement, Reference  # noqa: E402
from pmsm_control.control.registry import make_controller  # noqa: E402
from pmsm_control.experiments.metrics import compute_metrics  # noqa: E402
from pmsm_control.experiments.scenario import Piecewise, Scenario  # noqa: E402
from pmsm_control.experiments.simulate import simulate  # noqa: E402
from pmsm_control.model.params import DriveLimits, MotorParams  # noqa: E402

M, LIM = MotorParams(), DriveLimits()
RPM = 60.0 / (2.0 * np.pi)
REF = 600.0 / RPM
TIMINGS = ((0, False), (1, False), (1, True), (0, True))
PLANTS = ({}, {'L': 0.7}, {'L': 1.3}, {'Phi': 0.7}, {'Phi': 1.3})


def run(name, Ts, delay, comp, plant, gains=None):
    sc = Scenario('delay', 1.2, Ts, Piecewise((0.0,), (REF,)),
                  Piecewise((0.0, 0.6, 0.9), (0.5, 1.5, 0.5)), plant=plant,
                  computation_delay=delay)
    r = simulate(sc, make_controller(name, gains, M, LIM, Ts, comp), M, LIM, 0.03)
    speed, i_q = r.column('speed'), r.column('i_q')
    m = compute_metrics(r.column('t'), r.column('speed_ref'), speed, r.column('load_torque'))
    k = int(round(0.3 / Ts))
    k5, k6 = int(round(0.5 / Ts)), int(round(0.6 / Ts))
    return speed[-1], speed[k:].min(), speed[k:].max(), float(np.std(i_q[k5:k6])), m


def fmt(v, spec):
    return '   -  ' if v is None else format(v, spec)


def table(name, Ts, plants, gains=None, label=''):
    print(f'\n{name}, Ts = {Ts * 1e3:g} ms{label}')
    print('plant        delay pred | final   min..max rad/s | iq std A | overshoot resp  band  '
          'drop   rec   rise   rec (r/min, s)')
    for plant in plants:
        for delay, comp in TIMINGS:
            final, lo, hi, rip, m = run(name, Ts, delay, comp, plant, gains)
            tag = ','.join(f'{k} {v:g}' for k, v in plant.items()) or 'nominal'
            print(f'{tag:12s} {delay:5d} {"on " if comp else "off"}  | {final:6.2f} '
                  f'{lo:7.2f}..{hi:6.2f}   | {rip:7.3f}  | {fmt(m["overshoot_rpm"], "8.2f")} '
                  f'{fmt(m["response_time_s"], "5.3f")} {fmt(m["steady_band_rpm"], "6.2f")} '
                  f'{fmt(m["load_up_drop_rpm"], "6.2f")} {fmt(m["load_up_recovery_s"], "5.3f")} '
                  f'{fmt(m["load_down_rise_rpm"], "6.2f")} '
                  f'{fmt(m["load_down_recovery_s"], "5.3f")}')


def step_cost(calls, repeats):
    meas, ref = Measurement(0.1, 2.0, 60.0), Reference(60.0, 0.0, 0.0)
    out = {}
    for comp in (False, True):
        c = make_controller('bntsmc_ftdo', None, M, LIM, 1e-3, comp)
        c.step(meas, ref)                       # compile/load outside the timing
        times = []
        for _ in range(repeats):
            c.reset()
            t0 = time.perf_counter_ns()
            for _ in range(calls):
                c.step(meas, ref)
            times.append((time.perf_counter_ns() - t0) / calls)
        out[comp] = statistics.median(times)
    print(f'\nController.step (BNTSMC+FTDO), median of {repeats} x {calls} calls:')
    print(f'  predictor off (baseline)  {out[False]:8.0f} ns')
    print(f'  predictor on              {out[True]:8.0f} ns  ({out[True] / out[False]:.2f}x)')


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--calls', type=int, default=20000)
    p.add_argument('--repeats', type=int, default=9)
    args = p.parse_args(argv)
    table('bntsmc_ftdo', 1e-3, PLANTS, None, ', paper gains')
    table('bntsmc_ftdo', 1e-3, PLANTS, {'bntsmc': {'k2': 800.0, 'k4': 900.0}},
          ', 1 ms gains k2 = 800, k4 = 900')
    for name, Ts in (('bc_ndo', 1e-3), ('bntsmc', 1e-3), ('pi', 1e-4), ('ntsmc_do', 1e-4),
                     ('bntsmc_ftdo', 1e-4)):
        table(name, Ts, ({},))
    step_cost(args.calls, args.repeats)


if __name__ == '__main__':
    main()
