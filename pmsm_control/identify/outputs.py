"""What an identification run leaves: the motor file, the report (md, json) and the fits (PNG).

- ``motor.yaml``: config/motor.yaml's format (``motor:``, ``limits:``), read by
  ``load_motor_file`` and ``design``; every value carries, in its comment, its
  standard error and the test that produced it (or where it came from when it was
  not identified: the user, the base motor file, the drive);
- ``report.md`` / ``report.json``: the plan, every estimate with its uncertainty and
  source, the further results (inverter voltage error, Coulomb friction, the drive's
  delay), the measured points of each test, the run's drive time;
- ``fits.png``: the R_s line, the step responses, the back-EMF line and the speed
  trace, when matplotlib is installed (else one line in the report says so).

Pure (no ROS); ``write_outputs`` writes every file at once or none.
"""
from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from pmsm_control.config_errors import ConfigError
from pmsm_control.identify.fits import Estimate
from pmsm_control.model.params import DriveLimits, MotorParams
from pmsm_control.output_files import write_outputs  # noqa: F401 (outputs.write_outputs)

UNITS = {'R_s': 'Ohm', 'L_d': 'H', 'L_q': 'H', 'Phi': 'Wb', 'J': 'kg m^2', 'B': 'N m s/rad',
         'n_p': '', 'V_dc': 'V', 'i_max': 'A', 'i_trip': 'A'}


def _num(v: float) -> str:
    return repr(float(v)) if isinstance(v, float) else str(v)


def _fmt_est(e: Estimate) -> str:
    sig = (f'+- {e.sigma:.2g} {e.unit} ({100 * e.relative:.2g} %)' if math.isfinite(e.sigma)
           else '+- n/a (two points)')
    return f'{sig}; {e.source}'


def identified_motor(result, n_p: int, base: tuple[MotorParams, DriveLimits] | None,
                     i_max: float) -> tuple[MotorParams, DriveLimits, dict] | None:
    """(motor, limits, where each value came from), or None when a motor value is
    neither identified nor in ``base``."""
    est = result.estimates
    src: dict[str, str] = {}
    values = {}
    for f in dataclasses.fields(MotorParams):
        name = f.name
        if name == 'n_p':
            values[name] = int(n_p)
            src[name] = 'given by the user (--n-p)'
        elif name in est:
            v = est[name].value
            if name == 'B' and v < 0.0:
                src[name] = f'identified {v:.3g} (below zero: within its error of 0), set to 0; ' \
                            + _fmt_est(est[name])
                v = 0.0
            else:
                src[name] = _fmt_est(est[name])
            values[name] = float(v)
        elif base is not None:
            values[name] = getattr(base[0], name)
            src[name] = 'not identified: from the base motor file (--motor)'
        else:
            return None
    if base is not None:
        limits = base[1]
        for name in ('V_dc', 'i_max', 'i_trip'):
            src[name] = 'from the base motor file (--motor)'
    else:
        V = result.facts.get('V_dc', math.nan)
        limits = DriveLimits(V_dc=float(V), i_max=float(i_max), i_trip=1.5 * float(i_max))
        src['V_dc'] = 'measured: the drive\'s u_dc, mean over the run'
        src['i_max'] = 'the identification\'s current limit (--i-max)'
        src['i_trip'] = '1.5 i_max (no base motor file: set it to your drive\'s trip level)'
    motor = MotorParams(**values)
    motor.validate('motor')
    limits.validate('limits')
    return motor, limits, src


def motor_yaml(motor: MotorParams, limits: DriveLimits, src: dict, header: list[str]) -> str:
    lines = [f'# {h}' if h else '#' for h in header]
    lines += ['# Each comment: the standard error (1 sigma, from the fit\'s residuals; sensor',
              '# gain errors are not in it, docs/identify.md) and the test that gave the value.',
              'motor:']
    for f in dataclasses.fields(MotorParams):
        v = getattr(motor, f.name)
        lines.append(f'  {f.name}: {_num(v)}  # {UNITS[f.name]}; {src[f.name]}'.replace(' ; ', ' '))
    lines.append('limits:')
    for f in dataclasses.fields(DriveLimits):
        lines.append(f'  {f.name}: {_num(getattr(limits, f.name))}  # {UNITS[f.name]}; {src[f.name]}')
    return '\n'.join(lines) + '\n'


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, Estimate):
        return _jsonable(obj.as_dict())
    if isinstance(obj, (np.floating, np.integer)):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def report_json(session, true_motor: MotorParams | None = None) -> dict:
    r, o = session.result, session.o
    doc = {'ok': r.error is None, 'error': r.error,
           'options': {'n_p': o.n_p, 'i_max': o.i_max, 'speed_max': o.speed_max, 'Ts': o.Ts,
                       'params': list(o.params), 'current_loop_rad_s': o.omega_c},
           'tests': list(session.tests),
           'estimates': r.estimates, 'extras': r.extras, 'facts': r.facts,
           'steps': [{'test': t, 'samples': b - a, 'seconds': (b - a) * o.Ts}
                     for t, a, b in r.steps],
           'drive_time_s': r.facts.get('duration_s', session.k * o.Ts)}
    if true_motor is not None:
        doc['true'] = {k: getattr(true_motor, k) for k in r.estimates}
        doc['error_relative'] = {k: (e.value / getattr(true_motor, k) - 1.0)
                                 if getattr(true_motor, k) else None
                                 for k, e in r.estimates.items()}
    return _jsonable(doc)


def report_md(session, plan: str, png_line: str, motor_line: str) -> str:
    r, o = session.result, session.o
    lines = ['# Motor identification', '',
             f'Status: {"ok" if r.error is None else "ABORTED: " + r.error}', '',
             '## Plan', '', plan, '', '## Identified', '',
             '| parameter | value | 1 sigma | relative | test |', '|---|---|---|---|---|']
    for name, e in r.estimates.items():
        rel = f'{100 * e.relative:.2g} %' if math.isfinite(e.sigma) else 'n/a'
        sig = f'{e.sigma:.3g}' if math.isfinite(e.sigma) else 'n/a'
        lines.append(f'| {name} | {e.value:.6g} {e.unit} | {sig} | {rel} | {e.source} |')
    lines.append(f'| n_p | {o.n_p} | - | - | given by the user |')
    if r.extras:
        lines += ['', '## Further results', '', '| quantity | value | 1 sigma | from |',
                  '|---|---|---|---|']
        for name, e in r.extras.items():
            sig = f'{e.sigma:.3g}' if math.isfinite(e.sigma) else 'n/a'
            lines.append(f'| {name} | {e.value:.6g} {e.unit} | {sig} | {e.source} |')
    facts = {k: v for k, v in r.facts.items() if not isinstance(v, (dict, list))}
    if facts:
        lines += ['', '| fact | value |', '|---|---|']
        lines += [f'| {k} | {v:.6g} |' if isinstance(v, float) else f'| {k} | {v} |'
                  for k, v in facts.items()]
    lines += ['', '## Steps (drive time)', '', '| test | samples | s |', '|---|---|---|']
    lines += [f'| {t} | {b - a} | {(b - a) * o.Ts:.3f} |' for t, a, b in r.steps]
    lines += ['', motor_line, '', png_line]
    return '\n'.join(lines) + '\n'


def plot_fits(session, path: Path) -> str:
    """fits.png; returns the report's line about it (also when matplotlib is missing)."""
    try:
        import matplotlib
        matplotlib.use('Agg')
        import matplotlib.pyplot as plt
    except ImportError:
        return 'Fits: not plotted (matplotlib is not installed; `pip install matplotlib`).'
    r = session.result
    rec = session.records()
    fig, ax = plt.subplots(2, 2, figsize=(11, 8))
    lv = r.facts.get('R_levels')
    if lv:
        i, u = np.array(lv['i_d']), np.array(lv['u_d'])
        R = r.estimates.get('R_s') or r.extras.get('R_s')
        ue = r.extras.get('u_e_d')
        ax[0, 0].plot(i, u, 'o', label='DC levels')
        if R and ue:
            x = np.linspace(0.0, i.max(), 10)
            ax[0, 0].plot(x, R.value * x + ue.value, '-', label=f'R_s = {R.value:.4g} Ohm')
        ax[0, 0].set_xlabel('i_d [A]')
        ax[0, 0].set_ylabel('u_d [V]')
        ax[0, 0].legend()
        ax[0, 0].set_title('R_s: slope of the DC levels')
    for w in r.windows:
        if w.test in ('L_d', 'L_q'):
            a = session._arrays(w)
            col = 'i_d' if w.test == 'L_d' else 'i_q'
            ax[0, 1].plot(a['t'] - a['t'][0], a[col], '.-', ms=2, label=f'{col} ({w.test} test)')
    ax[0, 1].set_xlabel('t [s]')
    ax[0, 1].set_ylabel('current [A]')
    ax[0, 1].legend()
    ax[0, 1].set_title('voltage steps at standstill')
    pts = r.facts.get('speed_points')
    Phi = r.estimates.get('Phi') or r.extras.get('Phi')
    if pts and Phi and 'R_s' in (r.estimates | r.extras):
        R = (r.estimates | r.extras)['R_s'].value
        w = np.array([p['omega'] for p in pts])
        y = np.array([p['u_q'] - R * p['i_q'] for p in pts])
        ax[1, 0].plot(session.o.n_p * w, y, 'o', label='constant speeds')
        ue = r.extras.get('u_e_q')
        x = np.linspace(0.0, session.o.n_p * w.max(), 10)
        ax[1, 0].plot(x, Phi.value * x + (ue.value if ue else 0.0), '-',
                      label=f'Phi = {Phi.value:.4g} Wb')
        ax[1, 0].set_xlabel('n_p omega [rad/s]')
        ax[1, 0].set_ylabel('u_q - R_s i_q [V]')
        ax[1, 0].legend()
        ax[1, 0].set_title('Phi: back EMF')
    if len(rec['t']):
        ax[1, 1].plot(rec['t'], rec['omega'], lw=0.8, label='omega [rad/s]')
        ax[1, 1].plot(rec['t'], 10.0 * rec['i_q'], lw=0.8, label='10 i_q [A]')
        ax[1, 1].set_xlabel('t [s]')
        ax[1, 1].legend()
        ax[1, 1].set_title('the whole run')
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return f'Fits: {path.name}.'


def json_text(doc: dict) -> str:
    return json.dumps(doc, indent=1, allow_nan=False) + '\n'
