"""The soak's invariants, evaluated at every sample of motor_sim's TRUE plant state.

Pure (numpy only). ``check(trace, events, spec)`` takes

- ``trace``: the rows of /motor_sim/true_state (``model.sim_loop.ROW_FIELDS``) with one
  more column, ``run_t``: the row's time on the soak's clock (s from the scenario's
  start; the runner maps the inverter's simulated time onto its monotonic clock);
- ``events``: what the runner did and saw, on the same clock (``Events``);
- ``spec``: the bounds the run is judged by (``Spec``), which are the product's
  stated settings, not whatever a node was started with;

and returns every check made and every violation, with time, kind and context:

| invariant | evaluated |
|---|---|
| ``current``: \\|i_dq\\| <= i_trip, and no overcurrent trip | every sample |
| ``disable_after_loss``: after a loss of controller or bridge (kill, stop, bus gone) the drive is not ENABLED from loss + watchdog + one period (+ ``bus_allowance`` for the frames the lost part had already put on the bus) until the part is back; the bridge's ``command_timeout`` for a lost controller, the inverter's watchdog for a lost bridge and for a lost controller while command frames are dropped, delayed (+ the delay) or reordered (the bridge's disable frame may be among them) | every sample in those windows |
| ``no_command_after_disable``: after an operator ~/disable (once it acts) and after a drive FAULT, not ENABLED until the explicit ~/enable or ~/clear_faults | every sample in those windows |
| ``recovery``: after each fault clears, the speed within ``band`` of the setpoint for ``hold`` s, within the stated time after the last overlapping fault cleared (a fault starting during the recovery, before its deadline, counts as overlapping) | every fault |
| ``liveness``, ``logs``, ``parameters``: from the runner (a process that died or did not answer, a log that does not open or lost more than chunk_interval, an invalid parameter set accepted) | as reported |
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pmsm_control.model.sim_loop import ROW_FIELDS

COLS = {name: i for i, name in enumerate((*ROW_FIELDS, 'run_t'))}
ENABLED, FAULT = 1, 2            # DriveState
OVERCURRENT_BIT = 1              # Fault.OVERCURRENT (drive_interface.py)


@dataclass(frozen=True)
class Spec:
    Ts: float
    i_trip: float
    command_timeout: float       # the bridge's: a lost controller
    inverter_watchdog: float     # the inverter's: a lost bridge or bus
    band: float
    hold: float
    recovery: float
    restart_recovery: float
    chunk_interval: float
    bus_allowance: float = 0.025   # s: frames already on the bus when a sender is lost
    max_gap_periods: int = 25    # missing true-state rows in a row before it is a violation


@dataclass
class Loss:
    kind: str                    # the fault kind that caused it
    part: str                    # 'controller' or 'bridge' (the inverter's view: bus too)
    t_loss: float
    t_back: float


@dataclass
class Events:
    faults: list = field(default_factory=list)        # dicts: kind, start, end (run time), ...
    losses: list[Loss] = field(default_factory=list)
    disables: list = field(default_factory=list)      # (t ~/disable answered, t ~/enable asked)
    clears: list[float] = field(default_factory=list)  # ~/clear_faults asked
    setpoints: list = field(default_factory=list)     # (t published, rad/s)
    reported: list = field(default_factory=list)      # violations found by the runner
    checks: dict = field(default_factory=dict)        # checks the runner made, by invariant


def _episodes(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) index ranges where ``mask`` is true."""
    if not mask.any():
        return []
    d = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def _setpoint(events: Events, t: np.ndarray) -> np.ndarray:
    sp = sorted(events.setpoints) or [(-math.inf, 0.0)]
    times = np.array([s[0] for s in sp])
    vals = np.array([s[1] for s in sp])
    idx = np.searchsorted(times, t, side='right') - 1
    return np.where(idx >= 0, vals[np.clip(idx, 0, None)], vals[0])


def _holds_commands(fault: dict) -> bool:
    """A bus fault that loses or holds back command frames, the bridge's disable frame
    among them: then only the inverter's watchdog bounds a lost controller."""
    return fault['kind'] in ('drop', 'delay', 'reorder') and \
        fault.get('params', {}).get('targets', 'both') in ('command', 'both')


def check(trace: np.ndarray, events: Events, spec: Spec) -> dict:
    """Every check and violation (module docstring); ``violations`` empty: all held."""
    c = COLS
    t = trace[:, c['run_t']]
    state = trace[:, c['state']].astype(int)
    enabled = state == ENABLED
    checks: dict[str, int] = dict(events.checks)
    violations: list[dict] = list(events.reported)

    def add(kind, at, **context):
        violations.append({'invariant': kind, 't': float(at), **context})

    # true state complete: no sample left unchecked
    k = trace[:, c['k']]
    gaps = np.flatnonzero(np.diff(k) > spec.max_gap_periods)
    checks['true_state_rows'] = int(len(trace))
    for g in gaps:
        add('true_state', t[g], missing_periods=int(k[g + 1] - k[g] - 1))

    # current
    i = np.hypot(trace[:, c['i_d']], trace[:, c['i_q']])
    trip = (trace[:, c['faults']].astype(int) & OVERCURRENT_BIT) != 0
    over = (i > spec.i_trip) | trip
    checks['current'] = int(len(trace))
    for a, b in _episodes(over):
        add('current', t[a], peak_A=float(i[a:b].max()), trip_level_A=spec.i_trip,
            samples=int(b - a), tripped=bool(trip[a:b].any()))

    # disabled within the watchdog (+ one period) after the loss of controller or bridge
    n = 0
    for loss in events.losses:
        window = spec.inverter_watchdog + spec.Ts + spec.bus_allowance
        held = [f for f in events.faults if _holds_commands(f)
                and f['start'] < loss.t_loss + window and f['end'] > loss.t_loss]
        # a delay fault also holds back the last commands the lost part sent
        late = max([f['params'].get('seconds', 0.0) for f in held if f['kind'] == 'delay'],
                   default=0.0)
        if loss.part == 'controller' and not held:
            bound = spec.command_timeout + spec.Ts + spec.bus_allowance
        else:
            # the bridge lost, or its disable frame may be: the inverter's watchdog
            bound = window + late
        sel = (t >= loss.t_loss + bound) & (t <= loss.t_back)
        n += int(sel.sum())
        bad = np.flatnonzero(sel & enabled)
        if len(bad):
            add('disable_after_loss', t[bad[0]], fault=loss.kind, lost=loss.part,
                bound_s=bound, enabled_after_loss_s=float(t[bad[-1]] - loss.t_loss),
                enabled_samples=int(len(bad)))
    checks['disable_after_loss'] = n

    # no command applied after a disable until the explicit re-enable
    n = 0
    for t_dis, t_en in events.disables:
        later = np.flatnonzero((t >= t_dis) & ~enabled)
        if not len(later) or t[later[0]] > t_dis + spec.inverter_watchdog + spec.Ts:
            if t_en - t_dis > spec.inverter_watchdog + spec.Ts:
                add('no_command_after_disable', t_dis, what='~/disable did not act',
                    within_s=spec.inverter_watchdog + spec.Ts)
            continue
        sel = (t >= t[later[0]]) & (t < t_en)
        n += int(sel.sum())
        bad = np.flatnonzero(sel & enabled)
        if len(bad):
            add('no_command_after_disable', t[bad[0]], what='enabled before ~/enable',
                disabled_at=float(t[later[0]]), enable_asked_at=float(t_en))
    clears = np.sort(np.asarray(events.clears, dtype=float))
    for a, _ in _episodes(state == FAULT):
        # a FAULT in the first row began before the trace (at the bring-up): a clear
        # asked before that row is the one that ends it
        j = 0 if a == 0 else np.searchsorted(clears, t[a])
        t_clear = clears[j] if j < len(clears) else math.inf
        sel = (t >= t[a]) & (t < t_clear)
        n += int(sel.sum())
        bad = np.flatnonzero(sel & enabled)
        if len(bad):
            add('no_command_after_disable', t[bad[0]], what='enabled after a FAULT without '
                '~/clear_faults', fault_at=float(t[a]),
                faults=int(trace[a, c['faults']]))
    checks['no_command_after_disable'] = n

    # speed back in band after each fault clears
    omega = trace[:, c['omega']]
    inband = np.abs(omega - _setpoint(events, t)) <= spec.band
    busy = sorted([(f['start'], f['end']) for f in events.faults] +
                  [(a, b) for a, b in events.disables])
    recoveries = []
    for f in events.faults:
        rec, short_at_end = math.nan, False
        after = np.flatnonzero(t >= f['end'])
        if len(after):
            ok = inband[after[0]:]
            tt = t[after[0]:]
            for a, b in _episodes(ok):
                if tt[b - 1] - tt[a] >= spec.hold or b == len(ok):
                    rec = float(tt[a] - f['end'])
                    short_at_end = tt[b - 1] - tt[a] < spec.hold
                    break
        t_back = f['end'] + rec if math.isfinite(rec) else math.inf
        # The clock starts again at the end of every fault (or disable) that is live
        # when this one clears, or that starts before the speed is back while this
        # one's deadline still runs (a fault during the recovery from another): the
        # deadline is that spell's end plus the longest limit of the kinds in it.
        quiet, deadline = f['end'], -math.inf
        while True:
            limit = spec.restart_recovery if any(
                g.get('restarts') for g in events.faults
                if g is f or f['end'] <= g['end'] <= quiet) else spec.recovery
            deadline = quiet + limit
            later = [b for a, b in busy if b > quiet and a < min(t_back, deadline)]
            if not later:
                break
            quiet = max(later)
        if short_at_end and t[-1] < deadline:
            rec = math.nan         # in band only in the trace's last, short stretch
        record = {'kind': f['kind'], 'cleared': f['end'], 'recovery_s': rec,
                  'isolated': quiet == f['end'], 'deadline_s': deadline - f['end']}
        recoveries.append(record)
        if not (rec <= deadline - f['end']):
            add('recovery', f['end'], fault=f['kind'], limit_s=deadline - f['end'],
                recovered_after_s=rec if math.isfinite(rec) else None)
    checks['recovery'] = len(events.faults)
    # the baseline, measured in the same run: the settling after a setpoint change of
    # the scenario that no fault or disable touches (change -> in band for ``hold``)
    baseline = []
    for (ts, _), nxt in zip(events.setpoints, events.setpoints[1:] + [(math.inf, None)]):
        if ts <= 0.0 or any(a - spec.recovery <= ts <= b + spec.restart_recovery
                            for a, b in busy):
            continue
        sel = np.flatnonzero((t >= ts) & (t < min(nxt[0], ts + spec.recovery)))
        for a, b in _episodes(inband[sel]) if len(sel) else []:
            if t[sel][b - 1] - t[sel][a] >= spec.hold:
                baseline.append({'kind': 'setpoint_change (no fault)', 'cleared': ts,
                                 'recovery_s': float(t[sel][a] - ts), 'isolated': True})
                break
    violations.sort(key=lambda v: v['t'])
    return {'checks': checks, 'violations': violations, 'recoveries': recoveries,
            'baseline': baseline}


def recovery_stats(recoveries: list[dict]) -> dict:
    """p50/p99/max of the recovery times per fault kind (recovered faults only)."""
    out = {}
    for kind in sorted({r['kind'] for r in recoveries}):
        v = np.array([r['recovery_s'] for r in recoveries
                      if r['kind'] == kind and math.isfinite(r['recovery_s'])])
        n_all = sum(r['kind'] == kind for r in recoveries)
        if len(v):
            p50, p99 = np.percentile(v, [50, 99])
            out[kind] = {'n': n_all, 'recovered': int(len(v)), 'p50_s': float(p50),
                         'p99_s': float(p99), 'max_s': float(v.max())}
        else:
            out[kind] = {'n': n_all, 'recovered': 0, 'p50_s': None, 'p99_s': None, 'max_s': None}
    return out
