#!/usr/bin/env python3
"""Chattering behind a real drive: the p/q and k1 sweep of docs/experiments.md.

    tools/run-local .venv/bin/python benchmarks/chatter_figures.py [--seeds 1,2,3]

Offline simulator (experiments/simulate.py), the paper's step_600 scenario
(config/scenarios/paper.yaml: 0.5 N m, shaped step to 600 r/min, Ts = 0.1 ms) and the
same at the drive's 1 ms, behind the ideal drive and behind config/drives/servo_2500.yaml
(one run per noise seed; the table gives the mean over the seeds and, in brackets, the
spread max - min). BNTSMC+FTDO with the paper's gains (config/gains/paper.yaml), one
gain changed at a time:

- p1/q1 (speed surface, eq. 8) and p2/q2 (current surface, eq. 15) together over
  5/3, 7/5 (the paper's), 9/7, 13/11;
- k1 (the sgn gain of the speed reaching law, eq. 12) over 1, 10 (the paper's), 50, 200, 1000;
- k3 (the sgn gain of the current reaching law, eq. 16) over 5, 50 (the paper's), 200, 1000.

Figures: metrics.ripple_metrics over the steady window (speed ripple p2p and RMS in
r/min, i_q ripple RMS in A, u_q chatter = total variation of u_q per second in V/s).
Then the five laws with the paper's gains on the same scenario, for the comparison of
chattering between laws. Simulated figures, the same on every machine.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pmsm_control.config_files import package_config  # noqa: E402
from pmsm_control.control.registry import load_gains_file, make_controller  # noqa: E402
from pmsm_control.experiments.metrics import ripple_metrics  # noqa: E402
from pmsm_control.experiments.scenario import load_scenarios, select  # noqa: E402
from pmsm_control.experiments.simulate import simulate  # noqa: E402
from pmsm_control.model.drive import IDEAL, named_profile  # noqa: E402
from pmsm_control.model.params import load_motor_file  # noqa: E402

KEYS = ('speed_ripple_p2p_rpm', 'speed_ripple_rms_rpm', 'iq_ripple_rms_a', 'uq_chatter_v_per_s')
HEAD = ('speed p2p r/min', 'speed RMS r/min', 'i_q RMS A', 'u_q chatter V/s')
LAWS = ('pi', 'bc_ndo', 'ntsmc_do', 'bntsmc', 'bntsmc_ftdo')


def ripple(sc, law, gains, motor, limits, drive):
    r = simulate(sc, make_controller(law, gains, motor, limits, sc.control_period), motor,
                 limits, gains['shaper'].tau, drive=drive)
    c = {n: r.column(n) for n in ('t', 'speed_ref', 'speed', 'load_torque', 'i_d', 'i_q', 'u_q')}
    return ripple_metrics(c['t'], c['speed_ref'], c['speed'], c['load_torque'], c['i_d'],
                          c['i_q'], c['u_q'])


def row(label, sc, law, gains, motor, limits, drives):
    cells = [label]
    for drive in drives:
        vals = np.array([[ripple(sc, law, gains, motor, limits, d)[k] for k in KEYS]
                         for d in drive])
        mean, spread = vals.mean(axis=0), np.ptp(vals, axis=0)
        cells += [f'{m:.3g}' + (f' ({s:.2g})' if len(drive) > 1 else '')
                  for m, s in zip(mean, spread)]
    print('| ' + ' | '.join(cells) + ' |', flush=True)


def header(first):
    cols = [first] + [f'{h}, {d}' for d in ('ideal', 'servo_2500') for h in HEAD]
    print('| ' + ' | '.join(cols) + ' |')
    print('|' + '---|' * len(cols))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--seeds', default='1,2,3', help='noise seeds of the servo drive')
    args = p.parse_args()
    seeds = [int(s) for s in args.seeds.split(',')]
    motor, limits = load_motor_file(package_config('motor.yaml'))
    paper = load_gains_file(package_config('gains/paper.yaml'))
    servo = named_profile('servo_2500')
    drives = ([IDEAL], [dataclasses.replace(servo, seed=s) for s in seeds])
    base = select(load_scenarios(package_config('scenarios/paper.yaml')), ['step_600'])[0]
    for Ts in (base.control_period, 1e-3):
        sc = dataclasses.replace(base, control_period=Ts)
        b = paper['bntsmc']

        def with_(**kw):
            return {**paper, 'bntsmc': dataclasses.replace(b, **kw)}
        print(f'\n### step_600 at Ts = {Ts * 1e3:g} ms, BNTSMC+FTDO, paper gains but one '
              f'(servo_2500: mean over seeds {args.seeds}, spread in brackets)\n')
        header('gain')
        for pq in ((5, 3), (7, 5), (9, 7), (13, 11)):
            row(f'p/q = {pq[0]}/{pq[1]}', sc, 'bntsmc_ftdo',
                with_(p1=pq[0], q1=pq[1], p2=pq[0], q2=pq[1]), motor, limits, drives)
        for k1 in (1.0, 10.0, 50.0, 200.0, 1000.0):
            row(f'k1 = {k1:g}', sc, 'bntsmc_ftdo', with_(k1=k1), motor, limits, drives)
        for k3 in (5.0, 50.0, 200.0, 1000.0):
            row(f'k3 = {k3:g}', sc, 'bntsmc_ftdo', with_(k3=k3), motor, limits, drives)
        print(f'\n### step_600 at Ts = {Ts * 1e3:g} ms, the five laws, paper gains\n')
        header('law')
        for law in LAWS:
            row(law, sc, law, paper, motor, limits, drives)


if __name__ == '__main__':
    main()
