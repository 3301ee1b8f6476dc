"""``design``: every law's gains from a motor file, the period and the delay, certified.

    design --motor FILE [--period S] [--delay 0|1] [--no-compensation]
           [--laws pi,...] [--no-certify] [--margin] [--out DIR]

Prints the bandwidths of rules R1-R5 (design/rules.py), the gains and, per law,
the stability certificate over the box of plant errors (design/certificate.py):
the largest spectral radius, the decay rate of the slowest mode, the worst plant
and operating point, and with ``--margin`` how far the box can grow. ``--out DIR``
writes

    DIR/controllers.yaml       gains file for ``experiment --gains`` (format of config/controllers.yaml)
    DIR/speed_controller.yaml  params file for ``speed_controller --ros-args --params-file``
    DIR/design.md, design.json the bandwidths, gains and certificate

all at once, after everything has been computed (a bad input or an interrupted run
leaves no partial files). ``--delay 1`` designs for a drive that applies each command
a period late; its law then runs behind the one-step predictor (the params file sets
``delay_compensation: true``) unless ``--no-compensation``. Bad input: one line
``error: <what>: <reason>``, exit 2.
"""
from __future__ import annotations

import dataclasses
import json
import math
import sys
from pathlib import Path

from pmsm_control.config_errors import ArgumentParser, ConfigError, check_number, exit_on_config_error
from pmsm_control.output_files import write_outputs

LAWS = ('pi', 'bc_ndo', 'ntsmc_do', 'bntsmc', 'bntsmc_ftdo')


def parse_args(argv):
    p = ArgumentParser(prog='design', description='Gains for a motor, period and delay, with a '
                                           'stability certificate over a box of plant errors.')
    p.add_argument('--motor', required=True, help='motor and drive limits file (config/motor.yaml format)')
    p.add_argument('--period', type=float, default=1e-3, help='control period Ts in s (default 1e-3)')
    p.add_argument('--delay', type=int, default=0, choices=(0, 1),
                   help='computation delay of the drive in periods (default 0)')
    p.add_argument('--no-compensation', action='store_true',
                   help='with --delay 1: no one-step predictor (design for the delay itself)')
    p.add_argument('--laws', default=','.join(LAWS), help='laws to certify (default: all five)')
    p.add_argument('--no-certify', action='store_true', help='gains only, no certificate')
    p.add_argument('--margin', action='store_true',
                   help='also find how far the box can grow (about 5x the certificate time)')
    p.add_argument('--out', type=Path, help='write the gains, params file and report here')
    return p.parse_args(argv)


def parse_laws(text: str) -> list[str]:
    names = [n.strip() for n in text.split(',') if n.strip()]
    if not names:
        raise ConfigError('--laws', 'empty list')
    for n in names:
        if n not in LAWS:
            raise ConfigError('--laws', f'unknown law {n!r} (known: {", ".join(LAWS)})')
    return list(dict.fromkeys(names))


def gains_yaml(gains: dict, header: str) -> str:
    """A gains file (config/controllers.yaml format) of ``{section: dataclass}``."""
    lines = [f'# {line}' if line else '#' for line in header.splitlines()]
    for section, g in gains.items():
        lines.append(f'{section}:')
        for f in dataclasses.fields(g):
            v = getattr(g, f.name)
            text = ('true' if v else 'false') if isinstance(v, bool) else repr(v)
            lines.append(f'  {f.name}: {text}')
    return '\n'.join(lines) + '\n'


def params_values(gains: dict, motor, limits, Ts: float, compensation: bool) -> dict:
    """Flat speed_controller parameters: motor, limits, period, predictor and all gains."""
    values = {'control_period': Ts, 'delay_compensation': compensation}
    for prefix, obj in [('motor', motor), ('limits', limits)] + list(gains.items()):
        for f in dataclasses.fields(obj):
            values[f'{prefix}.{f.name}'] = getattr(obj, f.name)
    return values


def _cert_record(cert, scale):
    label, op, rho = cert.worst()
    return {'stable': cert.stable, 'rho_max': rho, 'decay_rate_per_s': cert.decay_rate,
            'worst_plant': label, 'worst_point': {'omega': op.omega, 'T_L': op.T_L},
            'box_scale': scale, 'evaluations': len(cert.rho)}


def report_md(args, b, gains, certs: dict) -> str:
    lines = [f'# Design for {args.motor}: Ts = {args.period:g} s, delay {args.delay}'
             f'{" (compensated)" if b.delay and not args.no_compensation else ""}', '',
             '## Bandwidths (rules R1-R5, docs/design.md)', '',
             '| quantity | value |', '|---|---|',
             f'| dead time T_eff | {b.T_eff * 1e3:.3g} ms |',
             f'| current loop alpha_c | {b.alpha_c:.4g} rad/s |',
             f'| speed loop alpha_s | {b.alpha_s:.4g} rad/s |',
             f'| disturbance observer omega_o | {b.omega_o:.4g} rad/s |',
             f'| design load step D (as d1) | {b.D:.4g} rad/s^2 |', '',
             '## Gains', '']
    for section, g in gains.items():
        vals = ', '.join(f'{f.name} = {getattr(g, f.name)!r}' for f in dataclasses.fields(g))
        lines.append(f'- `{section}`: {vals}')
    if certs:
        lines += ['', '## Stability certificate', '',
                  'Spectral radius of the linearised sampled closed loop (plant ZOH, law, delay) '
                  'at four operating points, on the nominal plant and the 16 corners of the box '
                  'R_s, L, Phi x0.7/x1.3, J x0.5/x2 (design/certificate.py).', '',
                  '| law | certified | rho_max | slowest decay 1/s | worst plant | at omega, T_L | box scale |',
                  '|---|---|---|---|---|---|---|']
        for law, (cert, scale) in certs.items():
            label, op, rho = cert.worst()
            lines.append(f'| {law} | {"yes" if cert.stable else "NO"} | {rho:.4f} | '
                         f'{cert.decay_rate:.3g} | {label} | {op.omega:.1f} rad/s, {op.T_L:.2f} N m | '
                         f'{"-" if scale is None else f"{scale:.2f}"} |')
    return '\n'.join(lines) + '\n'


def _finite(obj):
    """inf/NaN (an unstable rho, a diverging mode) become null: JSON has no inf."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


@exit_on_config_error
def main(argv=None) -> int:
    args = parse_args(argv)
    from pmsm_control.control.speed_controller_params import render_params_yaml
    from pmsm_control.design.certificate import box_scale, certify
    from pmsm_control.design.rules import bandwidths, design_gains
    from pmsm_control.experiments.inputs import load_motor_strict

    check_number('--period', args.period, minimum=0.0, strict=True)
    laws = parse_laws(args.laws)
    motor, limits = load_motor_strict(args.motor)
    comp = bool(args.delay) and not args.no_compensation
    b = bandwidths(motor, limits, args.period, args.delay, compensation=comp)
    gains = design_gains(motor, limits, args.period, args.delay, compensation=comp)
    values = params_values(gains, motor, limits, args.period, comp)
    certs = {}
    if not args.no_certify:
        for law in laws:
            cert = certify(law, gains, motor, limits, args.period, args.delay, comp)
            scale = (box_scale(law, gains, motor, limits, args.period, args.delay, comp)
                     if args.margin else None)
            certs[law] = (cert, scale)
            label, op, rho = cert.worst()
            print(f'{law:12s} {"certified" if cert.stable else "NOT certified":14s} '
                  f'rho_max {rho:.4f} (worst {label} at {op.omega:.1f} rad/s, {op.T_L:.2f} N m)'
                  + (f', box scale {scale:.2f}' if scale is not None else ''), file=sys.stderr)
    md = report_md(args, b, gains, certs)
    print(md, end='')
    if args.out:
        header = (f'Designed by `design --motor {args.motor} --period {args.period:g} --delay '
                  f'{args.delay}` (design/rules.py, docs/design.md).')
        doc = {'motor_file': str(args.motor), 'period_s': args.period, 'delay': args.delay,
               'compensation': comp, 'bandwidths': dataclasses.asdict(b),
               'gains': {s: dataclasses.asdict(g) for s, g in gains.items()},
               'certificate': {law: _cert_record(c, s) for law, (c, s) in certs.items()}}
        write_outputs(args.out, {
            'controllers.yaml': gains_yaml(gains, header),
            'speed_controller.yaml': render_params_yaml(values=values, header=[header]),
            'design.md': md,
            'design.json': json.dumps(_finite(doc), indent=1, allow_nan=False) + '\n',
        })
        print(f'wrote {args.out}/controllers.yaml, speed_controller.yaml, design.md, design.json',
              file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
