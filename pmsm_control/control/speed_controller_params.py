"""The speed_controller's parameters, generated from the dataclasses (no ROS import).

Every parameter of the node is a field of one frozen dataclass, flattened to a dotted
ROS name ``<section>.<field>``:

- ``LoopSettings`` (no prefix): controller, control_period, state_timeout, ...
- ``MotorParams`` (``motor.``) and ``DriveLimits`` (``limits.``), model/params.py
- ``ShaperGains`` (``shaper.``) and every gain section of every controller
  (``pi.``, ``bntsmc.``, ...: ``registry.ALL_SECTIONS``, the sections of
  config/controllers.yaml), so that a switch of ``controller`` finds all gains declared.

``parameter_specs()`` lists them with default, type, description (the field's inline
comment in its dataclass, which carries the unit), range and read-only flag; the node
turns each into a ``ParameterDescriptor``. A gain added to a dataclass is therefore
declared without anybody touching the node. ``build_config(values)`` turns a flat
mapping back into validated dataclasses plus the cross-checks no single dataclass can
make, raising ``ConfigError`` naming the key; the node calls it on every change
*before* touching the running law.

Read-only (a live change cannot make them true; change them by restarting with a
params file): ``control_period`` (the law's Ts must equal the drive's sample period,
which the drive sets, not the operator; a wrong Ts detunes every discrete
integrator) and ``motor.n_p`` (the pole-pair count is the machine's construction).
Everything else may change live, the nominal motor model included (an identified
R_s or Phi, a new load inertia J): the law is rebuilt off-line, checked, and taken
over bumplessly like any gain change (control/bumpless.py; a switch of
delay_compensation is a hand-over to the same law with the predictor on or off, its
state carried over).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, Mapping

from pmsm_control import node_params
from pmsm_control.config_errors import ConfigError, check_number
from pmsm_control.model.params import DriveLimits, MotorParams, dataclass_from_mapping
from pmsm_control.node_params import ParamSpec, field_comments, flatten  # noqa: F401

_range = node_params.param_range
#: delay_compensation's values; a YAML/ROS bool true/false is taken as 'true'/'false'
DELAY_MODES = ('auto', 'true', 'false')


@dataclass(frozen=True)
class LoopSettings:
    """Node-level settings of the sampled loop (ROS names without prefix)."""

    controller: str = 'bntsmc_ftdo'  # active law: one of pi, bc_ndo, ntsmc_do, bntsmc, bntsmc_ftdo
    control_period: float = field(default=1.0e-3, metadata=_range(1.0e-5, 1.0))  # [s] Ts: period of the /drive/state samples
    state_timeout: float = field(default=0.02, metadata=_range(1.0e-4, 10.0))  # [s] no state this long -> zero command, enable=0
    speed_limit: float = field(default=125.0, metadata=_range(0.0, 1.0e4))  # [rad/s] largest |setpoint|; larger ones are clamped
    transfer_tau: float = field(default=0.02, metadata=_range(0.0, 10.0))  # [s] decay time of the bumpless-transfer offset (0: none)
    observed_batch: int = field(default=50, metadata=_range(0, 10000, 1))  # [samples] rows per message of ~/observed (seq, stamp, shaped reference, speed, i_d, i_q, d1_hat, u_d, u_q of every sample it answered: what /speed, /iq, /id, /d1_hat carry, at 1/observed_batch of their message rate, so that a subscriber in another process costs the loop little); 0: not published
    publish_observed: bool = True  # publish /speed, /iq, /id, /d1_hat per sample and, composed with the bridge (drive_stack), /drive/command for observers; false: not published (recorders see none of them; the loop is the same)
    delay_compensation: str = field(default='auto', metadata={'choices': DELAY_MODES, 'bool': True})  # one-step predictor (control/delay.py): auto (where the drive's reports of the command it applied show one period of delay), true (always: a drive that applies each command from the next period), false (never)
    max_command_lag: int = field(default=0, metadata=_range(0, 255, 1))  # [periods] the drive reports the command it applied: when it lags the sample it answered by more than this in 3 samples in a row, answer enable=0 until 3 samples in a row report it back within (the loop's dead time is then beyond what the predictor compensates); 0: off
    joint_name: str = 'motor'  # the rotor's name in /joint_states (sensor_msgs/JointState: unwrapped mechanical angle, speed, estimated torque; control/joint_state.py)

    def validate(self, prefix: str = '') -> None:
        """Checks of each field and between them; keys have no prefix (top-level names)."""
        from pmsm_control.control.registry import CONTROLLERS

        if self.controller not in CONTROLLERS:
            raise ConfigError('controller', f'unknown controller {self.controller!r} '
                              f'(known: {", ".join(sorted(CONTROLLERS))})')
        check_number('control_period', self.control_period, minimum=0.0, strict=True)
        check_number('state_timeout', self.state_timeout, minimum=0.0, strict=True)
        check_number('speed_limit', self.speed_limit, minimum=0.0)
        check_number('transfer_tau', self.transfer_tau, minimum=0.0)
        if not self.joint_name.strip():
            raise ConfigError('joint_name', 'must name the joint (not empty)')
        if self.delay_compensation not in DELAY_MODES:
            raise ConfigError('delay_compensation', f'must be auto, true or false, '
                              f'got {self.delay_compensation!r}')
        if self.state_timeout < 2.0 * self.control_period:
            raise ConfigError('state_timeout', f'must be >= 2 control periods '
                              f'({2 * self.control_period:g} s), got {self.state_timeout:g}')


# Live changes are allowed for every gain and for the nominal motor model (an
# identified R_s or Phi, a new load inertia J: the law is rebuilt off-line, checked,
# and taken over bumplessly like any gain change). Read-only are the facts a live
# change cannot make true: the drive sets the sample period, and the pole-pair count
# is the machine's construction.
READ_ONLY_SECTIONS: tuple[str, ...] = ()
READ_ONLY_NAMES = ('control_period', 'motor.n_p')


def _sections() -> dict[str, type]:
    """Prefix -> dataclass of every parameter group, in declaration order."""
    from pmsm_control.control.registry import ALL_SECTIONS

    out: dict[str, type] = {'': LoopSettings, 'motor': MotorParams, 'limits': DriveLimits}
    out.update((section, ALL_SECTIONS[section]) for section in ALL_SECTIONS)  # shaper, gains
    return out


#: descriptions of fields that carry no inline comment in their dataclass
_DESCRIPTIONS = {
    'limits.V_dc': '[V] DC-link voltage; the voltage command is limited to |u_dq| <= V_dc/sqrt(3)',
    'limits.i_max': '[A] current limit of the drive (peak i_q); every law keeps i_q inside it',
    'limits.i_trip': '[A] overcurrent trip level of the drive, > i_max (a run above it has '
                     'status tripped); the node does not act on it',
}


@lru_cache(maxsize=1)
def parameter_specs() -> tuple[ParamSpec, ...]:
    """Every parameter of the node, generated from the dataclasses' fields and defaults."""
    from pmsm_control.control.registry import CONTROLLERS

    return node_params.specs(
        _sections(), read_only=set(READ_ONLY_NAMES) | {f'{p}.*' for p in READ_ONLY_SECTIONS},
        descriptions=_DESCRIPTIONS,
        constraints={'controller': 'one of ' + ', '.join(sorted(CONTROLLERS))})


def defaults() -> dict[str, Any]:
    """Flat mapping name -> default of every parameter."""
    return node_params.defaults(parameter_specs())


@dataclass(frozen=True)
class SpeedControllerConfig:
    """Validated parameters of the node, grouped back into their dataclasses."""

    loop: LoopSettings
    motor: MotorParams
    limits: DriveLimits
    shaper: Any                      # ShaperGains
    gains: dict                      # section -> gains dataclass (all sections)

    def make_controller(self, name: str | None = None):
        """A fresh controller (``name`` or the configured one) from these parameters."""
        from pmsm_control.control.registry import make_controller

        return make_controller(name or self.loop.controller, self.gains, self.motor,
                               self.limits, self.loop.control_period,
                               self.compensation)

    @property
    def compensation(self) -> bool | str:
        """delay_compensation as the Controller takes it: True, False or 'auto'."""
        mode = self.loop.delay_compensation
        return mode if mode == 'auto' else mode == 'true'

    def make_shaper(self):
        from pmsm_control.control.shaper import ReferenceShaper

        return ReferenceShaper(self.shaper.tau, self.loop.control_period)


def build_config(values: Mapping[str, Any]) -> SpeedControllerConfig:
    """Validate a flat name -> value mapping (missing names keep their default).

    Raises ConfigError naming the offending parameter: unknown name, wrong type,
    a dataclass's own check (positive gains, odd p/q with 1 < p/q < 2, ...), or a
    cross-check between groups (``check_consistency``).
    """
    grouped: dict[str, dict] = {prefix: {} for prefix in _sections()}
    for name, value in values.items():
        if name == 'delay_compensation':
            value = _delay_mode(value)
        prefix, _, key = name.rpartition('.')
        if prefix not in grouped:
            raise ConfigError(name, 'unknown parameter')
        grouped[prefix][key] = value
    objs = {prefix: _from_mapping(cls, grouped[prefix], prefix)
            for prefix, cls in _sections().items()}
    config = SpeedControllerConfig(
        loop=objs.pop(''), motor=objs.pop('motor'), limits=objs.pop('limits'),
        shaper=objs.pop('shaper'), gains=objs)
    check_consistency(config)
    return config


def _delay_mode(value: Any) -> str:
    """delay_compensation's value: auto, true or false; the bools of the former bool
    parameter (a params file's ``true``, ``-p delay_compensation:=false``) as such."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if value not in DELAY_MODES:
        raise ConfigError('delay_compensation', f'must be auto, true or false, got {value!r}')
    return value


def _from_mapping(cls: type, data: dict, prefix: str):
    if prefix:
        return dataclass_from_mapping(cls, data, prefix)
    try:  # top-level names: dataclass_from_mapping always writes '<prefix>.<key>'
        return dataclass_from_mapping(cls, data, '_')
    except ConfigError as exc:
        raise ConfigError(exc.key.removeprefix('_.'), exc.reason) from None


def check_consistency(config: SpeedControllerConfig) -> None:
    """Cross-checks between groups that no dataclass can make alone."""
    motor, limits, loop = config.motor, config.limits, config.loop
    u_max = limits.u_max
    if limits.i_max * motor.R_s >= u_max:
        raise ConfigError('limits.i_max', f'R_s * i_max = {limits.i_max * motor.R_s:g} V '
                          f'exceeds the voltage limit V_dc/sqrt(3) = {u_max:g} V')
    back_emf = motor.n_p * motor.Phi * loop.speed_limit
    if back_emf >= u_max:
        raise ConfigError('speed_limit', f'back-EMF n_p Phi speed_limit = {back_emf:g} V reaches '
                          f'the voltage limit V_dc/sqrt(3) = {u_max:g} V (limits.V_dc = '
                          f'{limits.V_dc:g}); the setpoint could not be held')


def load_params_file(path, node_name: str = 'speed_controller') -> dict[str, Any]:
    """Flat parameters of ``node_name`` from a ROS 2 params file (``ros__parameters``)."""
    return node_params.load_params_file(path, node_name)


def render_params_yaml(node_name: str = 'speed_controller', values: Mapping[str, Any] | None = None,
                       header: list[str] | None = None) -> str:
    """config/speed_controller.yaml: every parameter, nested by section, described.

    Without ``values`` every value is its dataclass default; ``values`` (flat dotted
    names) overrides some of them, and is checked by ``build_config`` first, so a
    file written here is one the node accepts. ``header``: comment lines (without
    the ``#``) in place of the defaults' header.
    """
    values = dict(values or {})
    if values:
        build_config(values)             # ConfigError naming the key: nothing written
    return node_params.render_yaml(node_name, parameter_specs(), 'docs/speed_controller.md',
                                   'pmsm_control.control.speed_controller_params',
                                   values=values, header=header)


def render_markdown_table() -> str:
    """The parameter table of docs/speed_controller.md (checked by a test)."""
    return node_params.render_markdown(parameter_specs())


if __name__ == '__main__':  # regenerate: python -m pmsm_control.control.speed_controller_params yaml|markdown
    import sys

    print({'yaml': render_params_yaml, 'markdown': render_markdown_table}[sys.argv[1]](), end='')
