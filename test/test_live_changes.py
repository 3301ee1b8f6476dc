"""The offline simulator of live parameter changes (experiments/live_changes.py).

Without a change it must compute what the compiled loop (experiments/simulate.py)
computes, bit for bit, with and without computation delay and predictor: then the
two are one simulator and a change is the only difference. A change must act from
the first sample with k Ts >= t, through the node's bumpless hand-over, and a bad
change must be refused naming the entry, before anything runs.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pmsm_control.config_errors import ConfigError
from pmsm_control.config_files import package_config
from pmsm_control.control.bumpless import BumplessLaw
from pmsm_control.control.registry import load_gains_file, make_controller
from pmsm_control.control.speed_controller_params import build_config
from pmsm_control.experiments.live_changes import check_changes, law_values, simulate_live
from pmsm_control.experiments.scenario import load_scenarios, parse_scenarios, select
from pmsm_control.experiments.simulate import COL, simulate
from pmsm_control.model.params import load_motor_file
from pmsm_control.model.pmsm import PMSM

TS = 1e-3
GAINS = load_gains_file(package_config('controllers.yaml'))
MOTOR, LIMITS = load_motor_file(package_config('motor.yaml'))


def scenario(parameters=None, delay=0, duration=0.6, plant=None):
    raw = {'name': 'live', 'duration': duration, 'control_period': TS,
           'computation_delay': delay, 'speed_ref': [[0.0, 62.831853]],
           'load_torque': [[0.0, 0.5], [0.2, 2.0]]}
    if parameters is not None:
        raw['parameters'] = parameters
    if plant:
        raw['plant'] = plant
    return parse_scenarios({'scenarios': [raw]})[0]


def law(name='bntsmc_ftdo', delay=0):
    c = make_controller(name, GAINS, MOTOR, LIMITS, TS, delay_compensation=bool(delay))
    return c, law_values(name, c, MOTOR, LIMITS, 0.03)


@pytest.mark.parametrize('name', ['bntsmc_ftdo', 'pi', 'ntsmc_do'])
@pytest.mark.parametrize('delay', [0, 1])
def test_without_a_change_it_is_the_compiled_simulator_bit_for_bit(name, delay):
    sc = scenario(delay=delay, plant={'Phi': 1.3})
    c, values = law(name, delay)
    compiled = simulate(sc, c, MOTOR, LIMITS, 0.03).trace
    stepped = simulate_live(sc, values, MOTOR, LIMITS).trace
    assert np.array_equal(compiled, stepped, equal_nan=True)


def test_a_change_acts_from_its_sample_through_the_bumpless_hand_over():
    """Hand-made: the same pieces stepped here, the change queued before sample 300."""
    change = {'bntsmc.c1': 40.0, 'ftdo.L1': 160.0}
    sc = scenario([[0.3, change]])
    _, values = law()
    live = simulate_live(sc, values, MOTOR, LIMITS).trace
    config = build_config(values)
    bl = BumplessLaw(config.make_controller(), config.make_shaper(), config.loop.transfer_tau)
    bl.controller.reset()
    plant = PMSM(MOTOR, LIMITS)
    speed = []
    for k in range(sc.steps):
        if k == 300:
            new = build_config({**values, **change})
            bl.replace(new.make_controller(), new.make_shaper(), new.loop.transfer_tau)
        m = plant.measure()
        speed.append(m.omega)
        u = bl.step(m, 62.831853)
        plant.step(u.u_d, u.u_q, 0.5 if k < 200 else 2.0, TS)
    assert np.array_equal(live[:, COL['speed']], speed)
    # up to the change it is the unchanged run; after it, not
    c, _ = law()
    plain = simulate(scenario(), c, MOTOR, LIMITS, 0.03).trace
    assert np.array_equal(live[:300], plain[:300])
    assert live[300, COL['speed']] == plain[300, COL['speed']]
    assert np.max(np.abs(live[301:, COL['speed']] - plain[301:, COL['speed']])) > 0.01


def test_a_change_between_samples_acts_from_the_next_one():
    _, values = law()
    a = simulate_live(scenario([[0.3005, {'ftdo.L1': 160.0}]]), values, MOTOR, LIMITS).trace
    b = simulate_live(scenario([[0.301, {'ftdo.L1': 160.0}]]), values, MOTOR, LIMITS).trace
    c = simulate_live(scenario([[0.300, {'ftdo.L1': 160.0}]]), values, MOTOR, LIMITS).trace
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_integer_for_a_double_is_taken_and_bad_changes_are_refused_by_name():
    _, values = law()
    (k, change), = check_changes(scenario([[0.3, {'bntsmc.c1': 40}]]), values)
    assert k == 300 and change == {'bntsmc.c1': 40.0} and isinstance(change['bntsmc.c1'], float)
    for bad, key, reason in [
            ({'bntsmc.nope': 1.0}, 'parameters[0].bntsmc.nope', 'unknown'),
            ({'control_period': 2e-3}, 'parameters[0].control_period', 'read-only'),
            ({'bntsmc.p1': 11}, 'parameters[0].bntsmc.p1', ''),          # 11/5 > 2
            ({'ftdo.L1': -1.0}, 'parameters[0].ftdo.L1', '')]:
        with pytest.raises(ConfigError) as exc:
            check_changes(scenario([[0.3, bad]]), values)
        assert exc.value.key == f'scenarios.live.{key}' and reason in exc.value.reason, exc.value
    # the compiled loop refuses a scenario it would run without the change
    c, _ = law()
    with pytest.raises(ConfigError, match='live_changes'):
        simulate(scenario([[0.3, {'ftdo.L1': 160.0}]]), c, MOTOR, LIMITS, 0.03)


@pytest.mark.parametrize('raw, key', [
    ([[0.0, {'ftdo.L1': 1.0}]], 'parameters[0]'),          # t must be > 0
    ([[0.7, {'ftdo.L1': 1.0}]], 'parameters[0]'),          # beyond the duration
    ([[0.3, {'ftdo.L1': 1.0}], [0.2, {'ftdo.L1': 2.0}]], 'parameters[1]'),   # not sorted
    ([[0.3, {}]], 'parameters[0]'),
    ([[0.3, {'ftdo.L1': [1.0]}]], 'parameters[0].ftdo.L1'),
    ({'ftdo.L1': 1.0}, 'parameters'),
])
def test_bad_parameters_entries_name_their_key(raw, key):
    with pytest.raises(ConfigError) as exc:
        scenario(raw)
    assert exc.value.key == f'scenarios.live.{key}'


def test_the_shipped_gain_change_scenario_changes_the_run():
    """closed_loop.yaml's gain_change_600: what test_closed_loop compares the loop with.
    The change must matter well beyond that test's tolerances, or an ignored change
    would pass there: the 3 N m dip after it is deeper by several r/min."""
    sc = select(load_scenarios(package_config('scenarios/closed_loop.yaml')),
                ['gain_change_600'])[0]
    c, values = law()
    live = simulate_live(sc, values, MOTOR, LIMITS)
    plain = simulate(dataclasses.replace(sc, parameters=()), c, MOTOR, LIMITS, 0.03)
    assert live.status().status == 'ok'
    w, w0 = live.column('speed'), plain.column('speed')
    k_change, k_load = 700, 1000
    assert np.array_equal(w[:k_change + 1], w0[:k_change + 1])
    rpm = 60.0 / (2.0 * np.pi)
    dip, dip0 = (w[k_load:].min() - 62.831853) * rpm, (w0[k_load:].min() - 62.831853) * rpm
    assert dip < dip0 - 5.0, (dip, dip0)
