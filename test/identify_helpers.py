"""The scenario part of identify's end-to-end tests: load_step_600 on a true plant with a
controller built from a nominal motor file and gains (test_identify, test_identify_node)."""
from __future__ import annotations

import dataclasses
from pathlib import Path

from pmsm_control.control.registry import make_controller
from pmsm_control.design.rules import design_gains
from pmsm_control.experiments.metrics import compute_metrics
from pmsm_control.experiments.scenario import load_scenarios
from pmsm_control.experiments.simulate import simulate
from pmsm_control.model.params import DriveLimits, MotorParams

REPO = Path(__file__).resolve().parents[1]
LAW = 'bntsmc_ftdo'


def load_dip(true: MotorParams, nominal: MotorParams, limits: DriveLimits, gains=None
             ) -> tuple[str, float]:
    """(run status, larger load-up/load-down speed deviation [r/min]) of load_step_600
    (600 r/min, 3 N m on at 0.6 s and off at 1.1 s, Ts = 1 ms) with BNTSMC+FTDO built
    from ``nominal`` and ``gains`` (default: design's rules for ``nominal``) on the
    plant ``true``."""
    sc = next(x for x in load_scenarios(REPO / 'config' / 'scenarios' / 'closed_loop.yaml')
              if x.name == 'load_step_600')
    if gains is None:
        gains = design_gains(nominal, limits, sc.control_period, 0)
    ctrl = make_controller(LAW, gains, nominal, limits, sc.control_period)
    plant = {k: getattr(true, k) / getattr(nominal, k)
             for k in ('R_s', 'L_d', 'L_q', 'Phi', 'J', 'B')}
    res = simulate(dataclasses.replace(sc, plant=plant), ctrl, nominal, limits, 0.03)
    assert abs(res.true.J / true.J - 1.0) < 1e-12 and abs(res.true.Phi / true.Phi - 1.0) < 1e-12
    m = compute_metrics(res.column('t'), res.column('speed_ref'), res.column('speed'),
                        res.column('load_torque'))
    return res.status().status, max(abs(m['load_up_drop_rpm']), abs(m['load_down_rise_rpm']))
