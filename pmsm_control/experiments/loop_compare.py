"""The closed loop of the real nodes beside the offline simulator: alignment, comparison.

Timing, the one thing to get right before comparing (DESIGN.md, "Timing of one
sample"): the offline simulator (experiments/simulate.py) evaluates the piecewise
setpoint and load at t_k = k Ts, applying a breakpoint t_b from the first sample
with k Ts >= t_b (to within 1e-6 Ts): the controller sees the new speed_ref at
sample k_b and the load acts on the period [t_kb, t_kb + Ts). The closed loop
reproduces that exactly in lockstep: closed_loop holds motor_sim *before* sample
k_b (``/motor_sim/run_until``), publishes the new /speed_ref and /load_torque,
waits until every subscriber has acknowledged them, and only then lets sample k_b
go out. So the remaining differences are

- CAN quantisation: the feedback carries omega in 1e-4 rad/s, the currents in 1 mA,
  theta in 9.6e-5 rad, the command u_d, u_q in 10 mV (config/pmsm_drive.dbc);
Start: speed_controller (re)starts its law from the measured state at the first
sample in which the drive is ENABLED, and the drive is enabled by its first
command. So closed_loop first runs ``PREROLL`` = 1 sample with speed_ref = 0 and
no load (the law at rest commands zero voltage; the drive gets enabled), and the
scenario's t = 0 is motor_sim's sample k0 = 1: the law then starts there from
rest exactly as the offline simulator starts it at its k = 0. Scenario sample j is
motor_sim's sample j + k0.

In real time the setpoints are published by the wall clock and take effect within
a period or two; the comparison is then only indicative.

``segments`` lists the hold points of a scenario; ``assemble_trace`` turns
motor_sim's rows (ROW_FIELDS, model/sim_loop.py) into the simulator's trace
columns; ``compare`` measures the difference; ``write_outputs`` writes the trace
CSV and the report (markdown + JSON).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from pmsm_control.experiments.metrics import METRIC_KEYS, RIPPLE_KEYS
from pmsm_control.experiments.scenario import Piecewise, Scenario
from pmsm_control.experiments.simulate import COL, TRACE_COLUMNS
from pmsm_control.model.sim_loop import ROW_FIELDS
from pmsm_control.units import RPM_PER_RAD_S

EPS = 1e-6          # fraction of Ts: a breakpoint at t_b applies from k Ts = t_b (simulate.py)
PREROLL = 1         # samples before the scenario's t = 0 (module docstring)
R = {name: i for i, name in enumerate(ROW_FIELDS)}


def first_sample(t_b: float, Ts: float) -> int:
    """The first sample k with k Ts >= t_b (to within EPS Ts), as the simulator decides."""
    k = max(0, int(math.floor(t_b / Ts)) - 1)
    while k * Ts + EPS * Ts < t_b:
        k += 1
    return k


def value_at(signal: Piecewise, k: int, Ts: float) -> float:
    return signal(k * Ts + EPS * Ts)


@dataclass(frozen=True)
class Segment:
    """Samples [k_start, k_end) with constant speed_ref [rad/s] and load_torque [N m]."""

    k_start: int
    k_end: int
    speed_ref: float
    load_torque: float


def segments(scenario: Scenario, cuts=()) -> list[Segment]:
    """The scenario cut at every breakpoint of either signal and at the samples ``cuts``
    (a live parameter change's: closed_loop sets it there): the lockstep hold points."""
    Ts, n = scenario.control_period, scenario.steps
    starts = {0, *cuts}
    for sig in (scenario.speed_ref, scenario.load_torque):
        starts.update(first_sample(t, Ts) for t in sig.times[1:])
    starts = sorted(k for k in starts if k < n)
    ends = starts[1:] + [n]
    return [Segment(a, b, value_at(scenario.speed_ref, a, Ts),
                    value_at(scenario.load_torque, a, Ts)) for a, b in zip(starts, ends)]


COUNTER_TURN = 256      # the drive's sample counter is 8 bits (drive_can/counters.py)


def answers_by_k(kk: np.ndarray, omega: np.ndarray, answered
                 ) -> tuple[np.ndarray, np.ndarray, int | None]:
    """The controller's answers to motor_sim's samples ``kk`` (sorted, unique): d1_hat
    per sample (NaN where none), which samples were answered, and the seq offset used
    (None: no answers).

    ``answered``: (seq, omega, d1_hat) of the controller's answered samples. The seq is
    the bridge's unwrapped counter, which starts at the first counter it hears, so
    k = seq + m 256 for one whole m: the m that matches most answers to samples, then
    the one whose measured speeds agree best with motor_sim's, then the smallest |m|
    (0: the bridge heard sample 0, as in closed_loop).
    """
    seq, w_obs, d1 = (np.asarray(a, dtype=float) for a in answered)
    d1_k, hit = np.full(len(kk), np.nan), np.zeros(len(kk), dtype=bool)
    if not len(seq) or not len(kk):
        return d1_k, hit, None
    seq = seq.astype(np.int64)

    def match(m):
        target = seq + m * COUNTER_TURN
        idx = np.clip(np.searchsorted(kk, target), 0, len(kk) - 1)
        return idx, kk[idx] == target
    lo = (int(kk[0]) - int(seq.max())) // COUNTER_TURN
    hi = -(-(int(kk[-1]) - int(seq.min())) // COUNTER_TURN)
    best = None
    for m in range(lo, hi + 1):
        idx, ok = match(m)
        if ok.any():
            key = (-int(ok.sum()), round(float(np.mean(np.abs(omega[idx[ok]] - w_obs[ok]))), 9),
                   abs(m))
            best = min(best, (key, m)) if best else (key, m)
    if best is None:
        return d1_k, hit, None
    m = best[1]
    idx, ok = match(m)
    d1_k[idx[ok]], hit[idx[ok]] = d1[ok], True
    return d1_k, hit, m * COUNTER_TURN


def assemble_trace(rows: np.ndarray, answered, scenario: Scenario,
                   k0: int = PREROLL) -> tuple[np.ndarray, list[str]]:
    """Trace (TRACE_COLUMNS) of scenario samples 0..N-1 from motor_sim's rows, and notes.

    motor_sim's sample k is scenario sample k - k0 (t = (k - k0) Ts); earlier rows
    (the pre-roll) are left out. ``answered``: (seq, omega, d1_hat) of every sample the
    controller answered (its ~/observed rows, bringup/driver.py), matched to the rows
    by seq (``answers_by_k``); a row no answer matched has d1_hat NaN (noted).
    """
    notes = []
    Ts, n = scenario.control_period, scenario.steps
    rows = rows.reshape(-1, len(ROW_FIELDS))
    rows = rows[np.argsort(rows[:, R['k']], kind='stable')]
    kk = rows[:, R['k']].astype(np.int64)
    keep = np.ones(len(kk), dtype=bool)
    keep[1:] = kk[1:] != kk[:-1]
    rows, kk = rows[keep], kk[keep]
    d1_hat, hit, offset = answers_by_k(kk, rows[:, R['omega']], answered)
    run = kk >= k0
    d1_hat, hit, rows, k = d1_hat[run], hit[run], rows[run], kk[run] - k0
    if offset is None:
        notes.append('d1_hat left empty: the controller answered no sample of '
                     '/motor_sim/true_state')
    elif (unanswered := int(np.count_nonzero(~hit))):
        notes.append(f'{unanswered} of {len(k)} samples without an answer of the controller '
                     f'(d1_hat NaN there)')
    missing = n - int(np.count_nonzero((k >= 0) & (k < n)))
    if missing:
        notes.append(f'{missing} of {n} samples missing from /motor_sim/true_state')
    out = np.full((len(rows), len(TRACE_COLUMNS)), np.nan)
    out[:, COL['t']] = k * Ts
    out[:, COL['speed_ref']] = [value_at(scenario.speed_ref, int(i), Ts) for i in k]
    for col, field in (('speed', 'omega'), ('i_d', 'i_d'), ('i_q', 'i_q'), ('u_d', 'u_d'),
                       ('u_q', 'u_q'), ('load_torque', 'load_torque')):
        out[:, COL[col]] = rows[:, R[field]]
    out[:, COL['d1_hat']] = d1_hat
    planned = np.array([value_at(scenario.load_torque, int(i), Ts) for i in k])
    off = int(np.count_nonzero(np.abs(planned - out[:, COL['load_torque']]) > 1e-9))
    if off:
        notes.append(f'load torque differs from the schedule in {off} samples')
    return out, notes


def compare(loop: np.ndarray, offline: np.ndarray) -> dict[str, float]:
    """Differences loop - offline over the common samples (SI, and r/min for speed)."""
    n = min(len(loop), len(offline))
    d = {}
    for col in ('speed', 'i_q', 'i_d', 'u_q'):
        e = loop[:n, COL[col]] - offline[:n, COL[col]]
        d[f'{col}_rms'] = float(np.sqrt(np.mean(e * e))) if n else math.nan
        d[f'{col}_max_abs'] = float(np.max(np.abs(e))) if n else math.nan
    d['speed_rms_rpm'] = d['speed_rms'] * RPM_PER_RAD_S
    d['speed_max_abs_rpm'] = d['speed_max_abs'] * RPM_PER_RAD_S
    d['samples'] = n
    return d


def metric_differences(loop: Mapping[str, Any], offline: Mapping[str, Any]) -> dict:
    """loop - offline per metric key (None where either is None)."""
    out = {}
    for key in METRIC_KEYS:
        a, b = loop.get(key), offline.get(key)
        out[key] = None if a is None or b is None else float(a) - float(b)
    return out


def _fmt(v: Any) -> str:
    if v is None:
        return '-'
    if isinstance(v, float):
        return f'{v:.4g}'
    return str(v)


def format_markdown(doc: Mapping[str, Any]) -> str:
    """The human report of one closed-loop run."""
    m_loop, m_off, m_diff = doc['metrics']['closed_loop'], doc['metrics']['offline'], \
        doc['metrics']['difference']
    c = doc['comparison']
    lines = [f"# Closed loop: {doc['scenario']} ({doc['mode']})", '',
             doc.get('description', ''), '',
             f"speed_controller ({doc['controller']}) -> drive_bridge -> CAN "
             f"(python-can-remote) -> motor_sim, Ts = {doc['control_period'] * 1e3:g} ms, "
             f"{doc['samples']} samples, {doc['wall_s']:.1f} s wall "
             f"({doc['periods_per_s']:.0f} periods/s).", '',
             '| metric | closed loop | offline simulator | difference |', '|---|---|---|---|']
    st = doc.get('status') or {}
    if st:      # the run status (experiments/metrics.py, run_status) above the metrics
        lines.append('| status | ' + ' | '.join(
            f"{st[k]['status']}: {st[k]['reason']}".replace('|', '\\|')
            for k in ('closed_loop', 'offline')) + ' | |')
    for key in METRIC_KEYS:
        lines.append(f'| {key} | {_fmt(m_loop.get(key))} | {_fmt(m_off.get(key))} | '
                     f'{_fmt(m_diff.get(key))} |')
    rip = doc.get('ripple') or {}
    for key in RIPPLE_KEYS if rip else ():      # steady ripple and chattering (metrics.py)
        a, b = rip['closed_loop'].get(key), rip['offline'].get(key)
        diff = None if a is None or b is None else a - b
        lines.append(f'| {key} | {_fmt(a)} | {_fmt(b)} | {_fmt(diff)} |')
    lines += ['', 'Trajectory, closed loop - offline (same samples): speed RMS '
              f"{c['speed_rms']:.4g} rad/s ({c['speed_rms_rpm']:.3g} r/min), max "
              f"{c['speed_max_abs']:.4g} rad/s; i_q RMS {c['i_q_rms']:.4g} A, max "
              f"{c['i_q_max_abs']:.4g} A.", '']
    if doc.get('notes'):
        lines += ['Notes:', *[f'- {n}' for n in doc['notes']], '']
    lines += ['Files:', *[f'- {k}: {v}' for k, v in doc['files'].items()], '']
    return '\n'.join(lines)


def _finite(obj):
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def write_report(out_dir: Path, doc: Mapping[str, Any]) -> tuple[Path, Path]:
    """report.md and report.json in ``out_dir``."""
    md, js = out_dir / 'report.md', out_dir / 'report.json'
    md.write_text(format_markdown(doc))
    js.write_text(json.dumps(_finite(dict(doc)), indent=1, allow_nan=False) + '\n')
    return md, js
