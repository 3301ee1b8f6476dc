"""The offline simulator for a scenario with live parameter changes (``parameters:``).

A scenario's ``parameters: [[t, {name: value}], ...]`` changes the running
controller's parameters, as ``ros2 param set`` does on speed_controller: the node
builds the new law from all its parameter values (control/speed_controller_params.py,
``build_config``) and its ``BumplessLaw`` (control/bumpless.py) takes it over at the
next sample. This module runs the same thing without ROS: the node's own pieces
(``build_config``, ``SpeedLoop.build_law``'s parts, ``BumplessLaw``) sample by sample
on the plant kernel of model/pmsm.py, with the timing of experiments/simulate.py
(sample at t_k, setpoint and load at t_k, command held over [t_k, t_k + Ts), or
acting one period later with ``computation_delay: 1``; a change at t is taken over
at the first sample with k Ts >= t, as a breakpoint). Without changes it computes
what ``simulate`` computes, bit for bit (test/test_live_changes.py), so the compiled
loop and this one are the same simulator; this one is slower (Python per sample) and
only for the ideal drive.

``law_values`` gives the speed_controller parameters of a built controller (what
closed_loop writes into the node's parameter file), so that the offline run and the
node start from the same values and apply the same changes to them.
"""
from __future__ import annotations

import dataclasses
import time
from typing import Any, Mapping

import numpy as np

from pmsm_control.config_errors import ConfigError
from pmsm_control.control.base import Controller
from pmsm_control.control.bumpless import BumplessLaw
from pmsm_control.experiments.scenario import Scenario, true_motor
from pmsm_control.experiments.simulate import TRACE_COLUMNS, RunResult
from pmsm_control.model.params import DriveLimits, MotorParams
from pmsm_control.model.pmsm import PMSM

EPS = 1e-6          # fraction of Ts: a breakpoint at t_b applies from k Ts = t_b (simulate.py)


def law_values(name: str, controller: Controller, motor: MotorParams, limits: DriveLimits,
               shaper_tau: float) -> dict[str, Any]:
    """speed_controller's parameters (flat dotted names) that build ``controller``:
    the law's name, Ts, predictor, shaper, nominal motor, limits and its gain sections."""
    values: dict[str, Any] = {'controller': name, 'control_period': controller.Ts,
                              'delay_compensation': bool(controller.delay_compensation),
                              'shaper.tau': float(shaper_tau)}
    for prefix, obj in (('motor', motor), ('limits', limits)):
        for f in dataclasses.fields(obj):
            values[f'{prefix}.{f.name}'] = getattr(obj, f.name)
    for section in type(controller).sections:
        gains = controller.gains[section]
        for f in dataclasses.fields(gains):
            values[f'{section}.{f.name}'] = getattr(gains, f.name)
    return values


def coerce(values: Mapping[str, Any], change: Mapping[str, Any], key: str) -> dict[str, Any]:
    """``change`` with each value of the type the parameter has in ``values`` (an integer
    written for a double parameter becomes a float, as YAML gives ``160`` for 160.0);
    a name ``values`` lacks, or another type, is left for ``build_config`` to refuse."""
    from pmsm_control.control.speed_controller_params import parameter_specs

    known = {spec.name for spec in parameter_specs()}
    out = {}
    for name, value in change.items():
        if name not in known:
            raise ConfigError(f'{key}.{name}', 'unknown speed_controller parameter')
        old = values.get(name)
        if isinstance(old, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        out[name] = value
    return out


def change_samples(scenario: Scenario) -> list[tuple[int, dict]]:
    """(first sample k with k Ts >= t, changes) of each entry of ``scenario.parameters``."""
    Ts = scenario.control_period
    out = []
    for t, change in scenario.parameters:
        k = max(0, int(t / Ts) - 1)
        while k * Ts + EPS * Ts < t:
            k += 1
        out.append((k, dict(change)))
    return out


def check_changes(scenario: Scenario, values: Mapping[str, Any]) -> list[tuple[int, dict]]:
    """``change_samples`` with each change coerced and checked by building the node's
    configuration with it (and every earlier one); ConfigError names the entry."""
    from pmsm_control.control.speed_controller_params import READ_ONLY_NAMES, build_config

    current = dict(values)
    out = []
    for i, (k, change) in enumerate(change_samples(scenario)):
        key = f'scenarios.{scenario.name}.parameters[{i}]'
        change = coerce(current, change, key)
        for name in change:
            if name in READ_ONLY_NAMES:
                raise ConfigError(f'{key}.{name}', 'read-only: cannot change on a running node')
        current.update(change)
        try:
            build_config(current)
        except ConfigError as exc:
            raise ConfigError(f'{key}.{exc.key}', exc.reason) from None
        out.append((k, change))
    return out


def simulate_live(scenario: Scenario, values: Mapping[str, Any], motor: MotorParams,
                  limits: DriveLimits) -> RunResult:
    """Run ``scenario`` (ideal drive) with the law that speed_controller's parameters
    ``values`` build, applying ``scenario.parameters`` as the node would.

    ``motor`` is the nominal model of the plant (``true_motor(motor, scenario)`` is
    simulated); the law's own nominal model is ``values``' ``motor.*``.
    """
    from pmsm_control.control.speed_controller_params import build_config

    if not scenario.drive.is_ideal:
        raise ConfigError(f'scenarios.{scenario.name}.parameters',
                          'live changes are simulated with the ideal drive only')
    Ts = scenario.control_period
    changes = dict(check_changes(scenario, values))
    current = dict(values)
    config = build_config(current)
    if abs(config.loop.control_period - Ts) > 1e-12 * Ts:
        raise ValueError(f'law built for Ts = {config.loop.control_period:g} s, scenario uses '
                         f'{Ts:g} s')
    law = BumplessLaw(config.make_controller(), config.make_shaper(), config.loop.transfer_tau)
    law.controller.reset()
    plant = PMSM(true_motor(motor, scenario), limits)
    n, delay = scenario.steps, scenario.computation_delay
    out = np.empty((n, len(TRACE_COLUMNS)))
    h_d = h_q = 0.0                     # delay 1: the command waiting for the next period
    t0 = time.perf_counter()
    for k in range(n):
        t = k * Ts
        if k in changes:                # queued now, taken over by this sample's step
            current.update(changes[k])
            config = build_config(current)
            law.replace(config.make_controller(), config.make_shaper(),
                        config.loop.transfer_tau)
        r = scenario.speed_ref(t + EPS * Ts)
        T_L = scenario.load_torque(t + EPS * Ts)
        meas = plant.measure()
        u = law.step(meas, r)
        if delay:
            v_d, v_q, h_d, h_q = h_d, h_q, u.u_d, u.u_q
        else:
            v_d, v_q = u.u_d, u.u_q
        a_d, a_q = plant.step(v_d, v_q, T_L, Ts)
        out[k] = (t, r, meas.omega, meas.i_d, meas.i_q, a_d, a_q, law.d1_hat, T_L)
    wall = time.perf_counter() - t0
    return RunResult(scenario.name, config.loop.controller, out, motor,
                     true_motor(motor, scenario), limits, wall)
