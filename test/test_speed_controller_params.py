"""Parameter generation and validation of the speed_controller (pure: no ROS graph)."""
import dataclasses
from pathlib import Path

import pytest

from pmsm_control.config_errors import ConfigError
from pmsm_control.control.registry import ALL_SECTIONS
from pmsm_control.control.speed_controller_params import (
    LoopSettings, build_config, defaults, field_comments, load_params_file, parameter_specs,
    render_markdown_table)
from pmsm_control.model.params import DriveLimits, MotorParams

REPO = Path(__file__).resolve().parents[1]


def test_every_dataclass_field_is_a_parameter_with_its_default():
    specs = {s.name: s for s in parameter_specs()}
    groups = {'': LoopSettings, 'motor': MotorParams, 'limits': DriveLimits, **ALL_SECTIONS}
    expected = set()
    for prefix, cls in groups.items():
        for f in dataclasses.fields(cls):
            name = f'{prefix}.{f.name}' if prefix else f.name
            expected.add(name)
            assert specs[name].default == getattr(cls(), f.name)
            assert type(specs[name].default) is type(getattr(cls(), f.name))
    assert set(specs) == expected
    assert {'bntsmc.p1', 'ftdo.L1', 'pi.speed_kp', 'bc_ndo.l', 'ntsmc_do.eta', 'shaper.tau',
            'motor.R_s', 'limits.V_dc', 'controller', 'control_period', 'state_timeout',
            'speed_limit'} <= set(specs)


def test_every_parameter_is_described_and_typed():
    for s in parameter_specs():
        assert s.description, f'{s.name}: add an inline comment (with unit) to its dataclass field'
        assert s.type in ('double', 'integer', 'bool', 'string')
        if s.type in ('double', 'integer'):
            lo, hi, _ = s.range
            assert lo <= s.default <= hi, s.name


def test_read_only_are_exactly_the_hardware_facts():
    ro = {s.name for s in parameter_specs() if s.read_only}
    assert ro == {'control_period', 'motor.n_p'}


def test_exponents_get_an_odd_step_range():
    specs = {s.name: s for s in parameter_specs()}
    for name in ('bntsmc.p1', 'bntsmc.q1', 'bntsmc.p2', 'bntsmc.q2', 'ntsmc_do.p', 'ntsmc_do.q'):
        assert specs[name].range == (1, 99, 2)
    assert specs['motor.n_p'].range[2] == 1


def test_field_comments_reads_the_inline_comment():
    assert field_comments(MotorParams)['R_s'] == 'stator phase resistance [Ohm]'


def test_params_file_equals_the_dataclass_defaults():
    values = load_params_file(REPO / 'config' / 'speed_controller.yaml')
    assert values == defaults()
    assert {k: type(v) for k, v in values.items()} == {k: type(v) for k, v in defaults().items()}


def test_docs_table_matches_the_declarations():
    text = (REPO / 'docs' / 'speed_controller.md').read_text()
    assert render_markdown_table() in text, \
        'regenerate: python -m pmsm_control.control.speed_controller_params markdown'


def test_delay_compensation_is_live_auto_by_default_and_takes_the_former_bools():
    spec = {s.name: s for s in parameter_specs()}['delay_compensation']
    assert (spec.type, spec.default, spec.read_only, spec.dynamic) == \
        ('string', 'auto', False, True)
    assert 'applied' in spec.description
    assert build_config({}).make_controller().delay_compensation == 'auto'
    for value, law_value in ((True, True), ('true', True), (False, False), ('false', False),
                             ('auto', 'auto')):
        config = build_config({'delay_compensation': value})
        for name in ('pi', 'bc_ndo', 'ntsmc_do', 'bntsmc', 'bntsmc_ftdo'):
            assert config.make_controller(name).delay_compensation is law_value or \
                config.make_controller(name).delay_compensation == law_value == 'auto'


def test_defaults_build_every_controller():
    config = build_config({})
    assert config.loop.controller == 'bntsmc_ftdo'
    for name in ('pi', 'bc_ndo', 'ntsmc_do', 'bntsmc', 'bntsmc_ftdo'):
        assert type(config.make_controller(name)).name == name
    assert config.make_shaper().tau == config.shaper.tau


@pytest.mark.parametrize('values, key, text', [
    ({'bntsmc.p1': 8}, 'bntsmc.p1', 'odd'),
    ({'bntsmc.p1': 11}, 'bntsmc.p1', 'p/q must lie in (1, 2)'),
    ({'bntsmc.p2': 5, 'bntsmc.q2': 5}, 'bntsmc.p2', 'p/q must lie in (1, 2)'),
    ({'bntsmc.k2': -1.0}, 'bntsmc.k2', '> 0'),
    ({'ftdo.lambda0': 0.0}, 'ftdo.lambda0', '> 0'),
    ({'bntsmc.c1': 'fast'}, 'bntsmc.c1', 'must be a number'),
    ({'bntsmc.c1': float('nan')}, 'bntsmc.c1', 'finite'),
    ({'bntsmc.nope': 1.0}, 'bntsmc.nope', 'unknown key'),
    ({'nosuch.x': 1.0}, 'nosuch.x', 'unknown parameter'),
    ({'bogus': 1.0}, 'bogus', 'unknown key'),
    ({'controller': 'lqr'}, 'controller', 'unknown controller'),
    ({'control_period': 0.0}, 'control_period', '> 0'),
    ({'state_timeout': 1e-3}, 'state_timeout', '2 control periods'),
    ({'limits.V_dc': 150.0}, 'speed_limit', 'back-EMF'),
    ({'limits.i_max': 300.0, 'limits.i_trip': 450.0}, 'limits.i_max', 'R_s * i_max'),
    ({'limits.i_max': 20.0}, 'limits.i_trip', 'must exceed i_max'),
    ({'motor.n_p': 0}, 'motor.n_p', 'positive integer'),
    ({'speed_limit': -1.0}, 'speed_limit', '>= 0'),
    ({'delay_compensation': 1}, 'delay_compensation', 'auto, true or false'),
    ({'delay_compensation': 'yes'}, 'delay_compensation', 'auto, true or false'),
])
def test_bad_values_name_the_parameter(values, key, text):
    with pytest.raises(ConfigError) as err:
        build_config(values)
    assert err.value.key == key
    assert text in err.value.reason


def test_bad_params_file_is_one_clear_error(tmp_path):
    path = tmp_path / 'p.yaml'
    path.write_text('other_node:\n  ros__parameters: {}\n')
    with pytest.raises(ConfigError, match='no speed_controller: ros__parameters'):
        load_params_file(path)
