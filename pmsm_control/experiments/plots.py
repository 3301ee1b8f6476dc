"""Speed-vs-time plots like the paper's Figs. 5-7: all controllers overlaid.

One PNG per scenario (matplotlib, Agg backend: no display needed). Speeds in
r/min for people; the dashed line is the setpoint. Scenarios with load steps get
two zoomed panels around load up and load down, where the differences between
the controllers are a few r/min over tenths of a second (Figs. 6-7); step
responses one panel zoomed on the approach to the setpoint (Fig. 5's insets).
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np

from pmsm_control.experiments.metrics import find_events
from pmsm_control.experiments.report import DISPLAY
from pmsm_control.experiments.scenario import Scenario
from pmsm_control.units import RPM_PER_RAD_S

ZOOM_BEFORE_S = 0.1
ZOOM_AFTER_S = 0.6
FULL_POINTS = 2000     # the whole-run panel needs no more; zooms keep every sample given


def plot_scenario(sc: Scenario, traces: Mapping[str, Mapping[str, np.ndarray]], path: Path) -> Path:
    """``traces``: controller -> {'t', 'speed_ref', 'speed', 'load_torque'} (SI)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    first = next(iter(traces.values()))
    t = first['t']
    events = [e for e in find_events(t, first['speed_ref'], first['speed'], first['load_torque'])
              if e.kind != 'setpoint']
    zooms = [(e.t - ZOOM_BEFORE_S, min(e.t + ZOOM_AFTER_S, t[-1]), e.kind.replace('_', ' '), None)
             for e in events[:2]]
    steps = [e for e in find_events(t, first['speed_ref'], first['speed'], first['load_torque'])
             if e.kind == 'setpoint']
    if not zooms and steps:        # step response: zoom on the approach to the setpoint (Fig. 5)
        e = max(steps, key=lambda ev: abs(ev.after - ev.before))
        r = e.after * RPM_PER_RAD_S
        half = max(0.03 * abs(e.after - e.before) * RPM_PER_RAD_S, 10.0)
        zooms = [(e.t + 0.1, min(e.t + 0.8, t[-1]), 'near the setpoint', (r - half, r + half))]
    fig, axes = plt.subplots(1, 1 + len(zooms), figsize=(5.5 + 3.5 * len(zooms), 4.0),
                             squeeze=False, gridspec_kw={'width_ratios': [2] + [1] * len(zooms)})
    axes = axes[0]
    for k, (ax, (lo, hi, title, ylim)) in enumerate(zip(axes, [(t[0], t[-1], sc.name, None), *zooms])):
        every = max(1, len(t) // FULL_POINTS) if k == 0 else 1
        sel = ((t >= lo) & (t <= hi)).nonzero()[0][::every]
        ax.plot(t[sel], first['speed_ref'][sel] * RPM_PER_RAD_S, 'k--', lw=1.0, label='setpoint')
        for ctrl, tr in traces.items():
            ts = tr['t']
            s = ((ts >= lo) & (ts <= hi)).nonzero()[0][::every]
            ax.plot(ts[s], tr['speed'][s] * RPM_PER_RAD_S, lw=1.0, label=DISPLAY.get(ctrl, ctrl))
        ax.set_xlabel('t (s)')
        if ylim:
            ax.set_ylim(*ylim)
        ax.set_title(title, fontsize=9)
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel('speed (r/min)')
    axes[0].legend(fontsize=8, loc='lower right')
    if sc.description:
        fig.suptitle(sc.description, fontsize=10)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
