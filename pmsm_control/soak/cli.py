"""soak: the closed loop of the real nodes under a seeded random schedule of faults,
its invariants checked at every sample of motor_sim's true plant state.

    make soak ARGS="--minutes 30 --seed 7"
    soak [--minutes M | --seconds S] [--seed N] [--kinds a,b,...] [--rate R]
         [--layout separate|stack] [--period TS] [--out DIR]
         [--recovery S] [--restart-recovery S] [--band RAD_S] [--hold S]
         [--node-param NODE:NAME=VALUE ...]

Writes DIR/report.json, report.md, timeline.png, the node logs and the MCAP logs;
exit 0 if no invariant was violated, 1 if one was, 2 on bad input (one line
``error: <what>: <reason>``). ``--node-param`` starts a node with another value than
the soak's (e.g. a watchdog switched off) while the invariants keep the soak's
bounds: that is how the checker is shown to fail. See docs/soak.md.
"""
from __future__ import annotations

import dataclasses
import datetime
import math
import sys
import time
from pathlib import Path

from pmsm_control.config_errors import EXIT_BAD_INPUT, ArgumentParser, ConfigError
from pmsm_control.soak.schedule import KINDS, Settings


def parse_args(argv):
    p = ArgumentParser(prog='soak', description=__doc__.split('\n')[0])
    g = p.add_mutually_exclusive_group()
    g.add_argument('--minutes', type=float, help='scenario length in minutes (default 1)')
    g.add_argument('--seconds', type=float, help='scenario length in seconds')
    p.add_argument('--seed', type=int, default=0, help='seed of the schedule (default 0)')
    p.add_argument('--kinds', default=','.join(KINDS),
                   help='fault kinds, comma-separated (default: all: ' + ', '.join(KINDS) + ')')
    p.add_argument('--rate', type=float, default=Settings.rate,
                   help='further faults per minute beyond one of each kind (default %(default)g)')
    p.add_argument('--layout', choices=('separate', 'stack'), default='separate',
                   help='separate: drive_bridge and speed_controller in processes of their '
                        'own; stack: both in one drive_stack (default: %(default)s)')
    p.add_argument('--period', type=float, default=Settings.period,
                   help='control period in s (default %(default)g; the gains are designed '
                        'for it by `design`)')
    p.add_argument('--recovery', type=float, default=Settings.recovery,
                   help='s for the speed to be back in band after a fault (default %(default)g)')
    p.add_argument('--restart-recovery', type=float, default=Settings.restart_recovery,
                   help='s for the same after a fault that restarts a process (default %(default)g)')
    p.add_argument('--band', type=float, default=Settings.band,
                   help='rad/s around the setpoint (default %(default)g)')
    p.add_argument('--bus-allowance', type=float, default=Settings.bus_allowance,
                   help='s added to the watchdog bound for frames the lost part had already put '
                        'on the bus (default %(default)g)')
    p.add_argument('--hold', type=float, default=Settings.hold,
                   help='s in band that count as recovered (default %(default)g)')
    p.add_argument('--node-param', action='append', default=[], metavar='NODE:NAME=VALUE',
                   help='start a node with this parameter value (the checks keep the soak\'s)')
    p.add_argument('--out', type=Path, help='output directory (default out/soak-<time>)')
    return p.parse_args(argv)


def settings_from(args) -> Settings:
    if args.seconds is not None:
        duration = args.seconds
    else:
        duration = 60.0 * (args.minutes if args.minutes is not None else 1.0)
    if not math.isfinite(duration) or duration <= 0:
        raise ConfigError('--minutes' if args.seconds is None else '--seconds',
                          f'must be > 0, got {args.seconds if args.seconds is not None else args.minutes:g}')
    kinds = tuple(k.strip() for k in args.kinds.split(',') if k.strip())
    return Settings(duration=duration, seed=args.seed, kinds=kinds, rate=args.rate,
                    period=args.period, recovery=args.recovery,
                    restart_recovery=args.restart_recovery, band=args.band, hold=args.hold,
                    bus_allowance=args.bus_allowance)


def main(argv=None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    from pmsm_control.soak.runner import Timing, parse_overrides
    try:
        s = settings_from(args)
        timing = Timing.for_period(s.period) if math.isfinite(s.period) and s.period > 0 \
            else None
        s.validate(timing.inverter_watchdog if timing else 0.0)
        try:
            overrides = parse_overrides(args.node_param)
        except ValueError as exc:
            raise ConfigError('--node-param', str(exc)) from None
        stamp = datetime.datetime.now().strftime('%Y%m%d-%H%M%S')
        out = args.out or Path('out') / f'soak-{stamp}'
        if out.exists() and any(out.iterdir()):
            raise ConfigError('--out', f'{out} exists and is not empty')
    except ConfigError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    out.mkdir(parents=True, exist_ok=True)
    return run(s, timing, args.layout, out, overrides)


def run(s: Settings, timing, layout: str, out: Path, overrides: dict) -> int:
    import numpy as np

    from pmsm_control.bringup.processes import BringupError
    from pmsm_control.model.params import load_motor_file
    from pmsm_control.config_files import package_config
    from pmsm_control.soak import invariants, report
    from pmsm_control.soak.runner import Soak, check_logs
    from pmsm_control.soak.schedule import make_plan

    motor, limits = load_motor_file(package_config('motor.yaml'))
    # N m at the drive's current limit, eq. (3) with i_d = 0 (T_e = n_p Phi i_q)
    peak = motor.n_p * motor.Phi * limits.i_max
    plan = make_plan(s, peak_torque=peak, longest_watchdog=timing.inverter_watchdog)
    soak = Soak(s, plan, layout, out, overrides, timing)
    t_wall = time.monotonic()
    failure = None
    try:
        raw = soak.run()
    except (BringupError, OSError) as exc:
        failure = str(exc)
        raw = {'rows': np.zeros((0, 11)), 't0': math.nan}
    except KeyboardInterrupt:
        print('error: interrupted; every process stopped', file=sys.stderr)
        return 130
    wall = time.monotonic() - t_wall
    rows, t0 = raw['rows'], raw['t0']
    if len(rows):
        rows = rows[np.argsort(rows[:, 0], kind='stable')]
        rows = rows[np.concatenate(([True], np.diff(rows[:, 0]) > 0))]
    run_t = rows[:, 1] + t0 - soak.t_run0 if len(rows) else np.zeros(0)
    trace = np.column_stack([rows, run_t]) if len(rows) else np.zeros((0, 12))
    if len(trace):            # the scenario only: the shutdown after it is no run
        trace = trace[(trace[:, -1] >= 0.0) & (trace[:, -1] <= soak.t_end)]
    logs, log_violations = check_logs(soak.segments, soak.chunk_interval)
    ev = soak.ev
    ev.reported.extend(log_violations)
    ev.checks['logs'] = len(soak.segments)
    ev.checks['parameters'] = sum(r.get('sent', 0) for r in soak.operator_results
                                  if r.get('kind') == 'param_storm')
    records = getattr(soak, 'records', [])
    ev.faults = [{'kind': r['kind'], 'start': r['t_start'],
                  'end': r['t_end'], 'params': r.get('params', {}),
                  'restarts': r['restarts']} for r in records
                 if 't_end' in r and not r.get('skipped')]
    if failure:
        ev.reported.append({'invariant': 'liveness', 't': soak.now() if soak.t_run0 == soak.t_run0
                            else math.nan, 'what': f'the run could not go on: {failure}'})
    spec = invariants.Spec(Ts=timing.Ts, i_trip=limits.i_trip,
                           command_timeout=timing.command_timeout,
                           inverter_watchdog=timing.inverter_watchdog, band=s.band, hold=s.hold,
                           recovery=s.recovery, restart_recovery=s.restart_recovery,
                           chunk_interval=soak.chunk_interval, bus_allowance=s.bus_allowance)
    result = invariants.check(trace, ev, spec)
    by_kind = report.faults_by_kind(records)
    missing = [k for k in s.kinds if by_kind.get(k, 0) == 0]
    doc = {'verdict': 'PASS' if not result['violations'] else 'FAIL',
           'settings': dataclasses.asdict(s), 'layout': layout,
           'timing': dataclasses.asdict(timing), 'i_trip': limits.i_trip,
           'wall_s': wall, 'samples': int(len(trace)),
           'faults_injected': sum(by_kind.values()), 'faults_by_kind': by_kind,
           'kinds_not_injected': missing,
           'checks': result['checks'], 'violations': result['violations'],
           'recovery': invariants.recovery_stats(result['recoveries']),
           'recoveries': result['recoveries'], 'faults': records,
           'baseline': invariants.recovery_stats(result['baseline']),
           'setpoints': ev.setpoints, 'disables': ev.disables, 'clears': ev.clears,
           'losses': [dataclasses.asdict(x) for x in ev.losses],
           'operator_results': soak.operator_results, 'logs': logs,
           'exit_codes': getattr(soak, 'exit_codes', {}), 'notes': soak.notes}
    if missing:
        doc['notes'].append(f"kinds asked for but not injected: {', '.join(missing)}")
    from pmsm_control.soak.invariants import COLS
    np.savez_compressed(out / 'trace.npz', trace=trace, columns=np.array(list(COLS)))
    files = report.write(out, doc, trace)
    files['trace'] = str(out / 'trace.npz')
    print(f"soak {doc['verdict']}: {doc['faults_injected']} faults in {s.duration:g} s "
          f"(seed {s.seed}, {layout}), {sum(result['checks'].values())} checks, "
          f"{len(result['violations'])} violations; wall {wall:.1f} s")
    for v in result['violations'][:20]:
        ctx = ', '.join(f'{k}={report._short(v[k])}' for k in v if k not in ('t', 'invariant'))
        print(f"  violation at {v['t']:.3f} s: {v['invariant']}: {ctx}")
    for kind, r in doc['recovery'].items():
        if r['p50_s'] is not None:
            print(f"  recovery {kind}: n {r['n']}, p50 {r['p50_s']:.3f} s, p99 {r['p99_s']:.3f} s,"
                  f" max {r['max_s']:.3f} s")
    for kind, r in doc['baseline'].items():
        if r['p50_s'] is not None:
            print(f"  baseline, {kind}: n {r['n']}, p50 {r['p50_s']:.3f} s, max {r['max_s']:.3f} s")
    for key, path in files.items():
        print(f'  {key}: {path}')
    return 1 if result['violations'] else 0


if __name__ == '__main__':
    sys.exit(main())
