"""The soak's report: report.json, report.md and timeline.png (no ROS)."""
from __future__ import annotations

import json
import math
from collections import Counter
from pathlib import Path

import numpy as np

from pmsm_control.soak.invariants import COLS
from pmsm_control.soak.schedule import KINDS


def _clean(obj):
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, (np.floating, np.integer)):
        return _clean(obj.item())
    return obj


def _short(x):
    return f'{x:.4g}' if isinstance(x, float) else x


def faults_by_kind(records: list[dict]) -> dict:
    done = [r for r in records if not r.get('skipped')]
    by = Counter(r['kind'] for r in done)
    return {k: by.get(k, 0) for k in KINDS}


def write(out: Path, doc: dict, trace: np.ndarray) -> dict[str, str]:
    files = {'json': str(out / 'report.json'), 'md': str(out / 'report.md')}
    png = timeline(out / 'timeline.png', trace, doc)
    if png:
        files['timeline'] = png
    doc['files'] = files
    (out / 'report.json').write_text(json.dumps(_clean(doc), indent=1) + '\n')
    (out / 'report.md').write_text(markdown(doc))
    return files


def markdown(doc: dict) -> str:
    s = doc['settings']
    lines = [f"# Soak: {doc['verdict']}", '',
             f"seed {s['seed']}, {s['duration']:g} s, layout {doc['layout']}, period "
             f"{doc['timing']['Ts'] * 1e3:g} ms, {doc['faults_injected']} faults injected, "
             f"{len(doc['violations'])} violations; wall {doc['wall_s']:.1f} s.", '',
             '## Faults injected', '', '| kind | category | injected |', '|---|---|---|']
    for k, n in doc['faults_by_kind'].items():
        lines.append(f'| {k} | {KINDS[k][0]} | {n} |')
    lines += ['', '## Checks', '', '| invariant | checks made |', '|---|---|']
    for k, n in doc['checks'].items():
        lines.append(f'| {k} | {n} |')
    lines += ['', '## Violations', '']
    if not doc['violations']:
        lines.append('None.')
    else:
        lines += ['| t [s] | invariant | context |', '|---|---|---|']
        for v in doc['violations']:
            ctx = ', '.join(f'{k}={_short(v[k])}' for k in v if k not in ('t', 'invariant'))
            t = '-' if v.get('t') is None or not math.isfinite(v['t']) else f"{v['t']:.3f}"
            lines.append(f"| {t} | {v['invariant']} | {ctx} |")
    lines += ['', '## Recovery (fault cleared -> speed in band)', '',
              f"band ±{s['band']:g} rad/s held {s['hold']:g} s; limit {s['recovery']:g} s, "
              f"{s['restart_recovery']:g} s for faults that restart a process "
              '(after the last overlapping fault cleared)', '',
              '| kind | n | recovered | p50 [s] | p99 [s] | max [s] |', '|---|---|---|---|---|---|']
    for k, r in doc['recovery'].items():
        f = (lambda x: '-' if x is None else f'{x:.3f}')
        lines.append(f"| {k} | {r['n']} | {r['recovered']} | {f(r['p50_s'])} | {f(r['p99_s'])} "
                     f"| {f(r['max_s'])} |")
    for k, r in doc.get('baseline', {}).items():
        f = (lambda x: '-' if x is None else f'{x:.3f}')
        lines.append(f"| baseline: {k} | {r['n']} | {r['recovered']} | {f(r['p50_s'])} | "
                     f"{f(r['p99_s'])} | {f(r['max_s'])} |")
    lines += ['', '## Logs', '']
    for lg in doc['logs']:
        lines.append(f"- {lg.get('path', '')}: " + ', '.join(
            f'{k}={v}' for k, v in lg.items() if k != 'path'))
    if doc['notes']:
        lines += ['', '## Notes', ''] + [f'- {n}' for n in doc['notes']]
    return '\n'.join(lines) + '\n'


def timeline(path: Path, trace: np.ndarray, doc: dict) -> str | None:
    try:
        import matplotlib
        matplotlib.use('Agg')
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    if not len(trace):
        return None
    c = COLS
    t = trace[:, c['run_t']]
    fig, (ax1, ax2, ax3) = plt.subplots(3, 1, sharex=True, figsize=(14, 8),
                                        gridspec_kw={'height_ratios': [3, 2, 2]})
    ax1.plot(t, trace[:, c['omega']], lw=0.6, label='speed (true)')
    sp = doc['setpoints']
    if sp:
        xs = [p[0] for p in sp] + [t[-1]]
        ax1.step(xs, [p[1] for p in sp] + [sp[-1][1]], where='post', lw=0.8, label='setpoint')
    ax1.set_ylabel('rad/s')
    ax1.legend(loc='upper right', fontsize=7)
    ax2.plot(t, np.hypot(trace[:, c['i_d']], trace[:, c['i_q']]), lw=0.6, label='|i_dq| (true)')
    ax2.axhline(doc['i_trip'], color='r', lw=0.8, ls='--', label='trip')
    ax2.plot(t, trace[:, c['state']] * 2, lw=0.6, label='state x2 (0 off, 1 on, 2 fault)')
    ax2.set_ylabel('A')
    ax2.legend(loc='upper right', fontsize=7)
    cats = sorted({KINDS[r['kind']][0] for r in doc['faults']})
    colors = dict(zip(cats, plt.cm.tab10.colors))
    kinds = list(KINDS)
    for r in doc['faults']:
        if r.get('skipped') or r.get('t_start') is None:
            continue
        y = kinds.index(r['kind'])
        ax3.plot([r['t_start'], max(r['t_end'], r['t_start'] + 0.05)], [y, y], lw=5,
                 color=colors[KINDS[r['kind']][0]], solid_capstyle='butt')
    for v in doc['violations']:
        if v.get('t') is not None and math.isfinite(v['t']):
            for ax in (ax1, ax2, ax3):
                ax.axvline(v['t'], color='r', lw=1.0)
    ax3.set_yticks(range(len(kinds)), kinds, fontsize=7)
    ax3.set_xlabel('s from the start of the scenario')
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return str(path)
