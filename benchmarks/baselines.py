#!/usr/bin/env python3
"""Figures of the three baselines (PI, BC+NDO, NTSMC+DO) beside BNTSMC+FTDO, same run.

    .venv/bin/python benchmarks/baselines.py report [--only step_600 load_600_3nm ...]
    .venv/bin/python benchmarks/baselines.py tune bc_ndo|ntsmc_do
    .venv/bin/python benchmarks/baselines.py observers
    .venv/bin/python benchmarks/baselines.py pi-units

``report`` runs the paper's scenarios (config/scenarios/paper.yaml) with the gains
of config/controllers.yaml and prints, per scenario, the metrics of
experiments/metrics.py for every controller next to the paper's figures.
``tune`` runs the grid search of docs/baselines.md on the short tuning scenarios
and prints the ranked candidates. ``observers`` measures the convergence of the
FTDO (paper gains) and of the NDO after a 3 N m load step at 600 r/min.
``pi-units`` compares the two readings of the paper's speed-PI gains.
All runs: plant model/pmsm.py, shaper tau from controllers.yaml, Ts = 0.1 ms.
"""
from __future__ import annotations

import argparse
import dataclasses
import itertools
import math
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from pmsm_control.config_errors import load_yaml_mapping  # noqa: E402
from pmsm_control.control.bc_ndo import BCNDO, BCNDOGains  # noqa: E402
from pmsm_control.control.bntsmc import BNTSMCGains  # noqa: E402
from pmsm_control.control.bntsmc_ftdo import BNTSMCFTDO  # noqa: E402
from pmsm_control.control.ftdo import FTDOGains  # noqa: E402
from pmsm_control.control.ntsmc_do import NTSMCDO, NTSMCDOGains  # noqa: E402
from pmsm_control.control.pi import PICascade, PIGains  # noqa: E402
from pmsm_control.experiments.metrics import compute_metrics  # noqa: E402
from pmsm_control.experiments.scenario import (Piecewise, Scenario,  # noqa: E402
                                               load_scenarios, select)
from pmsm_control.experiments.simulate import simulate  # noqa: E402
from pmsm_control.model.params import dataclass_from_mapping, load_motor_file  # noqa: E402
from pmsm_control.units import RPM_PER_RAD_S, rpm_to_rad_s  # noqa: E402

TS = 1e-4
CLASSES = {'pi': (PICascade, {'pi': PIGains}), 'bc_ndo': (BCNDO, {'bc_ndo': BCNDOGains}),
           'ntsmc_do': (NTSMCDO, {'ntsmc_do': NTSMCDOGains}),
           'bntsmc_ftdo': (BNTSMCFTDO, {'bntsmc': BNTSMCGains, 'ftdo': FTDOGains})}
SHOW = ('overshoot_rpm', 'response_time_s', 'load_up_drop_rpm', 'load_up_recovery_s',
        'load_down_rise_rpm', 'load_down_recovery_s')


def config():
    motor, limits = load_motor_file(REPO / 'config' / 'motor.yaml')
    data = load_yaml_mapping(REPO / 'config' / 'controllers.yaml')
    tau = float(data.get('shaper', {}).get('tau', 0.03))
    return motor, limits, data, tau


def build(name, data, motor, limits, **override):
    cls, sections = CLASSES[name]
    gains = {s: dataclass_from_mapping(g, data.get(s), s) for s, g in sections.items()}
    if override:
        s = next(iter(sections))          # the first section takes the overrides
        gains[s] = dataclasses.replace(gains[s], **override)
    return cls(gains, motor, limits, TS)


def metrics(run):
    c = run.column
    return compute_metrics(c('t'), c('speed_ref'), c('speed'), c('load_torque'))


def fmt(v):
    return '   -  ' if v is None else f'{v:6.2f}' if abs(v) < 10 else f'{v:6.1f}'


def report(args):
    motor, limits, data, tau = config()
    scenarios = select(load_scenarios(REPO / 'config' / 'scenarios' / 'paper.yaml'), args.only)
    names = ('pi', 'bc_ndo', 'ntsmc_do', 'bntsmc_ftdo')
    print(f'shaper tau = {tau} s, Ts = {TS} s, i_max = {limits.i_max} A; sim (paper)')
    for sc in scenarios:
        print(f'\n{sc.name}: ' + '  '.join(f'{k:>16s}' for k in SHOW))
        for name in names:
            m = metrics(simulate(sc, build(name, data, motor, limits), motor, limits, tau))
            cells = []
            for k in SHOW:
                paper = sc.paper.get(k, {}).get(name)
                cells.append(f'{fmt(m[k])} ({fmt(paper).strip():>5s})' if paper is not None
                             else f'{fmt(m[k])}        ')
            print(f'  {name:12s}' + '  '.join(f'{c:>16s}' for c in cells))


# --- tuning --------------------------------------------------------------------
def tuning_scenarios():
    """Short versions of the paper's cases: steps to 200/1000 r/min, 3 N m at 600."""
    out = []
    for rpm in (200, 1000):
        out.append(Scenario(f'step_{rpm}', 1.0, TS, Piecewise((0.0,), (rpm_to_rad_s(rpm),)),
                            Piecewise.constant(0.5)))
    out.append(Scenario('load_600_3nm', 2.0, TS, Piecewise((0.0,), (rpm_to_rad_s(600),)),
                        Piecewise((0.0, 0.8, 1.4), (0.5, 3.5, 0.5))))
    return out


def ripple(run, t0=0.6, t1=0.8):
    """Steady peak-to-peak of i_q [A] and speed [r/min] in [t0, t1) (chattering)."""
    t = run.column('t')
    sel = (t >= t0) & (t < t1)
    return (float(np.ptp(run.column('i_q')[sel])),
            float(np.ptp(run.column('speed')[sel])) * RPM_PER_RAD_S)


def score(ms, chatter):
    """Balance of response, overshoot, rejection and chattering (docs/baselines.md).

    Lower is better; each term is normalised by a typical value (10 r/min
    overshoot, 0.25 s response, 40 r/min load drop, 0.2 s recovery, 0.1 A of
    steady i_q ripple).
    """
    st200, st1000, ld = ms
    if None in (st200['response_time_s'], st1000['response_time_s'], ld['load_up_recovery_s'],
                ld['load_down_recovery_s']):
        return math.inf
    return (max(st200['overshoot_rpm'], st1000['overshoot_rpm']) / 10.0
            + st1000['response_time_s'] / 0.25
            + (abs(ld['load_up_drop_rpm']) + abs(ld['load_down_rise_rpm'])) / 2 / 40.0
            + (ld['load_up_recovery_s'] + ld['load_down_recovery_s']) / 2 / 0.2
            + chatter / 0.1)


#: ceiling on every baseline's speed-error gain [1/s]: the paper's own c1 (docs/baselines.md)
GAIN_CAP = 500.0
#: ceiling on the steady i_q ripple [A] (chattering)
RIPPLE_CAP = 0.05
E0 = 0.5     # rad/s (about 5 r/min): error at which the NTSM's gain is linearised


def speed_gain(name, g):
    """Small-signal gain from speed error to commanded acceleration a i_q* [1/s].

    BC+NDO: c1 (eq. 6). NTSMC+DO at |e1| = E0, inside the boundary layer:
    d/de [beta (q/p) e^(2-p/q) + (eta/phi) e^(p/q) / beta].
    """
    if name == 'bc_ndo':
        return g.c1
    alpha = g.p / g.q
    layer = (g.eta / g.phi) * alpha * E0 ** (alpha - 1.0) / g.beta if g.phi > 0 else math.inf
    return g.beta / alpha * (2.0 - alpha) * E0 ** (1.0 - alpha) + layer


GRIDS = {
    'bc_ndo': {'c1': [100.0, 200.0, 300.0, 500.0, 800.0], 'c2': [300.0, 600.0, 1200.0]},
    'ntsmc_do': {'beta': [100.0, 300.0, 600.0, 1000.0, 2000.0], 'eta': [1200.0],
                 'phi': [0.01, 0.02, 0.05, 0.1, 0.2]},
}


def tune(args):
    """Grid search: every candidate is run on the tuning scenarios and ranked by
    ``score``; candidates above GAIN_CAP or RIPPLE_CAP are listed as excluded."""
    motor, limits, data, tau = config()
    scs = tuning_scenarios()
    grid = GRIDS[args.controller]
    fixed = {}
    for item in args.set or []:
        k, v = item.split('=')
        fixed[k] = float(v)
    rows = []
    for values in itertools.product(*grid.values()):
        over = dict(zip(grid, values), **fixed)
        ctrl = build(args.controller, data, motor, limits, **over)
        runs = [simulate(sc, ctrl, motor, limits, tau) for sc in scs]
        ms = [metrics(r) for r in runs]
        rip_i, rip_w = ripple(runs[2])
        gain = speed_gain(args.controller, ctrl.gains[args.controller])
        ok = gain <= GAIN_CAP * (1 + 1e-9) and rip_i <= RIPPLE_CAP
        rows.append((0 if ok else 1, score(ms, rip_i), over, ms, rip_i, rip_w, gain))
    rows.sort(key=lambda r: (r[0], r[1]))
    f = lambda v: '-' if v is None else f'{v:.3f}'   # noqa: E731
    for bad, sc, over, (a, b, c), rip_i, rip_w, gain in rows[:args.top]:
        print(f'{"excluded " if bad else ""}score {sc:6.2f} {over}: gain {gain:.0f} 1/s, '
              f'os {a["overshoot_rpm"]:.1f}/{b["overshoot_rpm"]:.1f} r/min, '
              f'resp {f(a["response_time_s"])}/{f(b["response_time_s"])} s, '
              f'3Nm {c["load_up_drop_rpm"]:.1f}/{c["load_down_rise_rpm"]:.1f} r/min '
              f'rec {f(c["load_up_recovery_s"])}/{f(c["load_down_recovery_s"])} s, '
              f'ripple {rip_i:.3f} A {rip_w:.2f} r/min')


# --- observers and PI units ---------------------------------------------------
def observers(args):
    motor, limits, data, tau = config()
    for step in (1.0, 3.0):
        sc = Scenario('obs', 1.5, TS, Piecewise((0.0,), (rpm_to_rad_s(600),)),
                      Piecewise((0.0, 1.0), (0.5, 0.5 + step)))
        for name in ('bntsmc_ftdo', 'bc_ndo', 'ntsmc_do'):
            run = simulate(sc, build(name, data, motor, limits), motor, limits, tau)
            t, d1 = run.column('t'), run.column('d1_hat')
            before = d1[(t > 0.9) & (t < 1.0)].mean()
            after = -(0.5 + step + motor.B * rpm_to_rad_s(600)) / motor.J
            frac = (d1 - before) / (after - before)
            post = t >= 1.0
            times = []
            for level in (0.63, 0.9):
                k = np.flatnonzero(post & (frac >= level))
                times.append((t[k[0]] - 1.0) * 1e3 if k.size else math.nan)
            print(f'{step:.0f} N m, {name:12s}: d1_hat step {after - before:8.1f} rad/s^2, '
                  f'63 % after {times[0]:5.1f} ms, 90 % after {times[1]:5.1f} ms, '
                  f'overshoot {100 * (frac[post].max() - 1):5.1f} %')


def pi_units(args):
    motor, limits, data, tau = config()
    a_T = motor.n_p * motor.Phi / motor.J * 0.01      # a Ts_w: speed gain of one 10 ms sample
    for label, scale in (('error in rad/s', 1.0), ('error in r/min', RPM_PER_RAD_S)):
        kp, ki = 0.04 * scale, 0.5 * scale
        # discrete speed loop (ideal current loop): z^2 + (a Kp + a Ki T - 2) z + (1 - a Kp)
        roots = np.roots([1.0, a_T * kp + a_T * ki * 0.01 - 2.0, 1.0 - a_T * kp])
        wc = kp * motor.n_p * motor.Phi / motor.J
        sc = Scenario('u', 3.0, TS, Piecewise((0.0,), (rpm_to_rad_s(600),)),
                      Piecewise((0.0, 2.005), (0.5, 3.5)))
        gains = {'pi': PIGains(speed_kp=kp, speed_ki=ki)}
        run = simulate(sc, PICascade(gains, motor, limits, TS), motor, limits, tau)
        m = metrics(run)
        print(f'{label}: Kp = {kp:.3f} A/(rad/s), Ki = {ki:.2f} A/(rad/s)/s, crossover ~ '
              f'{wc:.0f} rad/s, discrete poles {np.round(roots, 3)} (|z| max '
              f'{np.abs(roots).max():.3f}; gain margin {2.0 / (a_T * kp):.2f}), '
              f'3 N m drop at 600 r/min {m["load_up_drop_rpm"]:.1f} r/min, recovery '
              f'{m["load_up_recovery_s"]} s')


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    sub = ap.add_subparsers(dest='cmd', required=True)
    r = sub.add_parser('report')
    r.add_argument('--only', nargs='*')
    t = sub.add_parser('tune')
    t.add_argument('controller', choices=sorted(GRIDS))
    t.add_argument('--set', nargs='*', help='fixed gains, e.g. l=100')
    t.add_argument('--top', type=int, default=10)
    sub.add_parser('observers')
    sub.add_parser('pi-units')
    args = ap.parse_args(argv)
    {'report': report, 'tune': tune, 'observers': observers, 'pi-units': pi_units}[args.cmd](args)


if __name__ == '__main__':
    main()
