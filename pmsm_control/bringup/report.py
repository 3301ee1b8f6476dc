"""closed_loop's results: the trace, the offline simulator's run of the same scenario,
metrics and run status of both, and the report (report.md, report.json). No ROS."""
from __future__ import annotations

import json
import math

import numpy as np

from pmsm_control.bringup.run_setup import Setup


def finish(setup: Setup, drv_rows: np.ndarray, answered, wall: float, codes: dict) -> dict:
    """Trace, offline run, metrics, report; returns the report document. ``answered``:
    (seq, omega, d1_hat) of the samples the controller answered (Driver.answered)."""
    from pmsm_control.experiments.loop_compare import (assemble_trace, compare,
                                                       metric_differences, write_report)
    from pmsm_control.experiments.report import write_csv
    from pmsm_control.experiments.metrics import compute_metrics, ripple_metrics
    from pmsm_control.experiments.simulate import COL, TRACE_COLUMNS, simulate, trace_status

    sc, out = setup.scenario, setup.out
    trace, notes = assemble_trace(drv_rows, answered, sc, k0=setup.k0)
    if setup.changes:      # live parameter changes: the node's own law, sample by sample
        from pmsm_control.experiments.live_changes import simulate_live
        offline_run = simulate_live(sc, setup.law_values, setup.motor, setup.limits)
    else:
        # the same drive and seed, from motor_sim's sample k0 (its noise is keyed on it)
        offline_run = simulate(sc, setup.controller, setup.motor, setup.limits,
                               setup.shaper_tau, k0=setup.k0)
    offline = offline_run.trace

    def metrics(tr):
        return compute_metrics(tr[:, COL['t']], tr[:, COL['speed_ref']], tr[:, COL['speed']],
                               tr[:, COL['load_torque']])
    m_loop, m_off = metrics(trace), metrics(offline)

    def ripple(tr):
        return ripple_metrics(*(tr[:, COL[c]] for c in ('t', 'speed_ref', 'speed', 'load_torque',
                                                        'i_d', 'i_q', 'u_q')))
    measured = None
    if offline_run.measured is not None:
        c = {n: offline_run.column(n) for n in ('t', 'speed_ref', 'load_torque', 'u_q',
                                                 'speed_meas', 'i_d_meas', 'i_q_meas')}
        measured = {'metrics': compute_metrics(c['t'], c['speed_ref'], c['speed_meas'],
                                               c['load_torque']),
                    'ripple': ripple_metrics(c['t'], c['speed_ref'], c['speed_meas'],
                                             c['load_torque'], c['i_d_meas'], c['i_q_meas'],
                                             c['u_q'])}
    status = {'closed_loop': trace_status(trace, setup.limits).as_dict(),
              'offline': trace_status(offline, setup.limits).as_dict()}
    write_csv(out / 'trace.csv', TRACE_COLUMNS, trace)
    write_csv(out / 'offline_trace.csv', TRACE_COLUMNS, offline)
    stats_path = out / 'motor_sim_stats.json'
    stats = json.loads(stats_path.read_text()) if stats_path.exists() else {}
    if stats.get('state') != 'DISABLED':
        notes.append(f"drive state at the end: {stats.get('state', 'unknown')} (expected DISABLED)")
    if stats.get('unanswered'):
        notes.append(f"motor_sim ran {stats['unanswered']} periods without an answer (lockstep "
                     f"resend limit): the loop left lockstep and the comparison is void")
    if stats.get('missed'):
        notes.append(f"motor_sim missed {stats['missed']} cycles of its real-time clock")
    if stats.get('trips'):
        notes.append(f"the drive tripped {stats['trips']} time(s): faults {stats.get('faults')}")
    files = {'trace': str(out / 'trace.csv'), 'offline trace': str(out / 'offline_trace.csv'),
             'motor_sim figures': str(stats_path), 'node logs': str(setup.axis.log_dir)}
    bags = sorted((out / 'log').glob('*.mcap')) if setup.record else []
    if bags:
        files['MCAP log'] = ', '.join(str(p) for p in bags)
    doc = {'scenario': sc.name, 'description': sc.description, 'mode': setup.mode,
           'namespace': setup.namespace or '/', 'node_id': setup.node_id,
           'bus': 'remote' if setup.shared_bus else 'virtual',
           'transport': setup.transport, 'cpu': setup.cpu, 'realtime_priority': setup.priority,
           'computation_delay': setup.delay, 'drive': setup.drive.as_dict(),
           'controller': setup.controller.name, 'control_period': setup.Ts,
           'parameter_changes': [{'sample': k, 'parameters': change}
                                 for k, change in setup.changes],
           'samples': int(len(trace)), 'wall_s': wall,
           'periods_per_s': len(trace) / wall if wall > 0 else math.nan,
           'status': status, 'metrics': {'closed_loop': m_loop, 'offline': m_off,
                       'difference': metric_differences(m_loop, m_off)},
           'ripple': {'closed_loop': ripple(trace), 'offline': ripple(offline)},
           # what the law measured offline: what a log of the real drive's loop shows
           'offline_measured': measured,
           'comparison': compare(trace, offline), 'motor_sim': stats,
           'drive_disabled_at_end': stats.get('state') == 'DISABLED',
           'exit_codes': codes, 'notes': notes, 'files': files}
    md, js = write_report(out, doc)
    doc['files'].update(report=str(md), report_json=str(js))
    write_report(out, doc)
    return doc


def write_axes_summary(out, runs, docs: list[dict]):
    """out/report.md and out/report.json of a run of several axes: one row per axis
    (its own report beside its trace in out/axisI/), a failed axis with its reason."""
    by_ns = {d['namespace']: d for d in docs}
    rows = []
    for r in runs:
        s = r.setup
        d = by_ns.get(s.namespace)
        row = {'namespace': s.namespace, 'node_id': s.node_id, 'scenario': s.scenario.name,
               'description': s.scenario.description}
        if d is None:
            row.update(status='failed', reason=r.error)
        else:
            c = d['comparison']
            row.update(status=d['status']['closed_loop']['status'],
                       reason=d['status']['closed_loop']['reason'], samples=d['samples'],
                       wall_s=d['wall_s'], periods_per_s=d['periods_per_s'],
                       speed_rms_vs_offline=c['speed_rms'],
                       speed_max_abs_vs_offline=c['speed_max_abs'],
                       drive_disabled_at_end=d['drive_disabled_at_end'],
                       metrics=d['metrics']['closed_loop'],
                       report=d['files'].get('report_json'))
        rows.append(row)
    js = out / 'report.json'
    js.write_text(json.dumps({'axes': rows}, indent=1, default=str) + '\n')
    lines = ['# closed_loop: several axes on one CAN bus', '',
             '| axis | node ID | scenario | status | samples | periods/s | speed RMS vs offline '
             '[rad/s] | drive disabled at end | report |',
             '|---|---|---|---|---|---|---|---|---|']
    for row in rows:
        if row['status'] == 'failed':
            lines.append(f"| {row['namespace']} | {row['node_id']} | {row['scenario']} | "
                         f"FAILED: {row['reason']} | | | | | |")
        else:
            lines.append(f"| {row['namespace']} | {row['node_id']} | {row['scenario']} | "
                         f"{row['status']} | {row['samples']} | {row['periods_per_s']:.0f} | "
                         f"{row['speed_rms_vs_offline']:.3g} | "
                         f"{'yes' if row['drive_disabled_at_end'] else 'NO'} | "
                         f"{row['report']} |")
    md = out / 'report.md'
    md.write_text('\n'.join(lines) + '\n')
    return md
