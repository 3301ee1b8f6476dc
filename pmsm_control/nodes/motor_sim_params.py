"""motor_sim's parameters, generated from dataclasses (no ROS import; node_params.py).

- ``SimSettings`` (top level): the bus, the files, the clock mode, the rig;
- ``InverterSettings`` (top level, model/inverter.py): timing and protection;
- ``PlantScales`` (``plant.``): factors on the true plant (the controller keeps the
  nominal model of the motor file);
- ``LockstepSettings`` (``lockstep.``): resends and the hold point;
- the drive (``drive.``, model/drive.py): ``drive.profile`` names the profile
  (config/drives/NAME.yaml or a file), and every ``drive.<section>.<field>`` of it and
  ``drive.seed`` is a parameter too, declared with the profile's value as its
  default, so that a value given to the node is an inline override of the profile
  (``drive_specs``). The magnitudes (noise, offsets, gains, dead time, drops, ripple,
  cogging, friction) are live; the structure (sensor kinds, lines, estimator, ADC,
  PWM frequency, seed) is read at start-up.

Live (a test rig changes them while the motor runs): ``load_torque``, ``plant.*``,
``lockstep.run_until``; everything else takes effect at start-up (read-only).
config/motor_sim.yaml and the table of docs/motor_sim.md are generated from here.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
from typing import NamedTuple

from pmsm_control import node_params
from pmsm_control.config_errors import ConfigError
from pmsm_control.model import drive as drive_model
from pmsm_control.model.drive import DriveProfile
from pmsm_control.model.inverter import InverterSettings, check_drive
from pmsm_control.node_params import param_range
from pmsm_control.realtime import MAX_PRIORITY

INF = math.inf
MODES = ('realtime', 'lockstep')
NODE_NAME = 'motor_sim'


@dataclass(frozen=True)
class SimSettings:
    """The simulated inverter's bus, files, clock and test-rig inputs."""

    interface: str = 'socketcan'  # python-can interface: socketcan, virtual, remote, ... (as drive_bridge's)
    channel: str = 'vcan0'  # CAN channel: vcan0, can0, ws://127.0.0.1:PORT/ (as drive_bridge's)
    bitrate: int = field(default=1_000_000, metadata=param_range(10_000, 1_000_000, 1))  # [bit/s] (socketcan: set with ip link)
    dbc_file: str = ''  # DBC file; empty: the package config/pmsm_drive.dbc
    node_id: int = field(default=0, metadata=param_range(0, 7, 1))  # the inverter's CAN node ID (one per axis on a bus): every frame ID is the DBC's + 2 x node_id (docs/can_protocol.md)
    node_id_check: float = field(default=0.1, metadata=param_range(0.0, 10.0))  # [s] at start, listen this long for another inverter's feedback or status on this node ID and refuse to start if one is heard; 0: no check
    motor_file: str = ''  # motor and limits YAML; empty: the package config/motor.yaml
    mode: str = field(default='realtime', metadata={'choices': MODES})  # realtime (fixed-rate clock) or lockstep (one period per command)
    status_period: float = field(default=0.01, metadata=param_range(1.0e-5, 10.0))  # [s] DriveStatus interval (also sent on every change); >= control_period
    load_torque: float = field(default=0.0, metadata=param_range(-1.0e3, 1.0e3))  # [N m] load torque T_L (also settable on /load_torque)
    load_interlock: bool = False  # the load torque acts only while the power stage is ENABLED (a dynamometer interlocked with the drive's ready signal); false: an active load that also drives a coasting rotor
    true_state_batch: int = field(default=50, metadata=param_range(0, 100_000, 1))  # rows per /motor_sim/true_state message (0: not published)
    stats_file: str = ''  # JSON file written at exit with the run figures; empty: none
    publish_clock: bool = True  # lockstep: publish /clock (rosgraph_msgs/Clock) at t = k Ts, the simulated time that nodes with use_sim_time follow; real time: never
    realtime_priority: int = field(default=0, metadata=param_range(0, MAX_PRIORITY, 1))  # SCHED_FIFO priority of the inverter clock thread, 1..99 (needs root or CAP_SYS_NICE; refused: a warning); 0: normal scheduling


@dataclass(frozen=True)
class PlantScales:
    """Factors on the true plant's parameters (``L`` scales L_d and L_q)."""

    R_s_scale: float = field(default=1.0, metadata=param_range(1.0e-3, 1.0e3))  # factor on the true plant's R_s
    L_d_scale: float = field(default=1.0, metadata=param_range(1.0e-3, 1.0e3))  # factor on the true plant's L_d
    L_q_scale: float = field(default=1.0, metadata=param_range(1.0e-3, 1.0e3))  # factor on the true plant's L_q
    L_scale: float = field(default=1.0, metadata=param_range(1.0e-3, 1.0e3))  # factor on the true plant's L_d and L_q (the paper's +/-30 % runs)
    Phi_scale: float = field(default=1.0, metadata=param_range(1.0e-3, 1.0e3))  # factor on the true plant's Phi
    J_scale: float = field(default=1.0, metadata=param_range(1.0e-3, 1.0e3))  # factor on the true plant's J
    B_scale: float = field(default=1.0, metadata=param_range(1.0e-3, 1.0e3))  # factor on the true plant's B

    def factors(self) -> dict[str, float]:
        """MotorParams.scaled() arguments of the factors that are not 1."""
        out = {name[:-len('_scale')]: getattr(self, name)
               for name in self.__dataclass_fields__}
        return {n: f for n, f in out.items() if f != 1.0}


@dataclass(frozen=True)
class LockstepSettings:
    """Lockstep resends and the hold point (real time: where the clock starts and stops)."""

    resend_timeout: float = field(default=0.1, metadata=param_range(1.0e-3, 60.0))  # [s] wall time before a sample is sent again
    max_resends: int = field(default=5, metadata=param_range(0, 1000, 1))  # resends before a period runs without an answer
    run_until: float = field(default=-1.0, metadata=param_range(-INF, INF))  # [s] hold point: sample k is sent only while k Ts < run_until (negative: none); real time: the clock starts and stops there; also on /motor_sim/run_until


SECTIONS = {'': (SimSettings, InverterSettings), 'plant': PlantScales,
            'lockstep': LockstepSettings}
LIVE = {'load_torque', 'lockstep.run_until'} | {f'plant.{f}' for f in PlantScales.__dataclass_fields__}


#: drive.* parameters a running motor_sim takes (the magnitudes of the effects)
DRIVE_LIVE = frozenset(
    [f'drive.current.{f}' for f in ('noise', 'offset_a', 'offset_b', 'gain_a', 'gain_b')]
    + [f'drive.inverter.{f}' for f in ('dead_time', 'device_drop', 'current_band', 'dc_ripple')]
    + [f'drive.mechanics.{f}' for f in ('cogging', 'cogging_2nd', 'coulomb', 'viscous')]
    + ['drive.position.resolver_noise'])
DRIVE_PROFILE = 'drive.profile'


class MotorSimConfig(NamedTuple):
    sim: SimSettings
    inverter: InverterSettings
    plant: PlantScales
    lockstep: LockstepSettings
    drive: DriveProfile


@lru_cache(maxsize=1)
def parameter_specs() -> tuple[node_params.ParamSpec, ...]:
    """motor_sim's own parameters and ``drive.profile`` (the other drive.* parameters:
    ``drive_specs``, their defaults depend on the profile)."""
    names = [node_params.ros_name(p, f) for p, cls in
             (('', SimSettings), ('', InverterSettings), ('plant', PlantScales),
              ('lockstep', LockstepSettings)) for f in cls.__dataclass_fields__.values()]
    own = node_params.specs(SECTIONS, read_only={n for n in names if n not in LIVE})
    profile = next(s for s in drive_model.parameter_specs() if s.name == DRIVE_PROFILE)
    return own + (profile._replace(read_only=True),)


def drive_specs(base: DriveProfile) -> tuple[node_params.ParamSpec, ...]:
    """The drive.* parameters but ``drive.profile``, each with ``base``'s value as its
    default; live: DRIVE_LIVE."""
    values = base.values()
    out = []
    for s in drive_model.parameter_specs():
        if s.name == DRIVE_PROFILE:
            continue
        v = values[s.name]
        out.append(s._replace(default=float(v) if s.type == 'double' else v,
                              read_only=s.name not in DRIVE_LIVE))
    return tuple(out)


def base_profile(values: dict) -> DriveProfile:
    """The profile ``drive.profile`` names (ConfigError: unknown, or a bad file)."""
    return drive_model.named_profile(values.get(DRIVE_PROFILE, 'ideal'), DRIVE_PROFILE)


def build_drive(values: dict, base: DriveProfile | None = None) -> DriveProfile:
    """The drive of the drive.* values over the profile they name; its name is the
    profile's, ``+inline`` where a value differs from it."""
    base = base or base_profile(values)
    own = {k: v for k, v in values.items() if k.startswith('drive.') and k != DRIVE_PROFILE}
    ref = base.values()
    inline = any(ref.get(k) != v for k, v in own.items())
    return drive_model.from_values(own, name=f'{base.name}+inline' if inline else base.name,
                                   description=base.description, base=base)


def build_config(values: dict, base: DriveProfile | None = None) -> MotorSimConfig:
    """Validated settings from a flat name -> value mapping; ConfigError names the key."""
    own = {k: v for k, v in values.items() if not k.startswith('drive.')}
    objs = node_params.build(own, SECTIONS, parameter_specs()[:-1])
    (sim, inverter), plant, lockstep = objs[''], objs['plant'], objs['lockstep']
    if sim.status_period < inverter.Ts:
        raise ConfigError('status_period', f'must be >= control_period ({inverter.Ts:g} s), '
                                           f'got {sim.status_period:g}')
    drive = build_drive(values, base)
    check_drive(drive, inverter)
    return MotorSimConfig(sim, inverter, plant, lockstep, drive)


def render_params_yaml() -> str:
    """config/motor_sim.yaml (checked by a test)."""
    return node_params.render_yaml(NODE_NAME, parameter_specs(), 'docs/motor_sim.md',
                                   'pmsm_control.nodes.motor_sim_params')


def render_markdown_table() -> str:
    """The parameter table of docs/motor_sim.md (checked by a test)."""
    return node_params.render_markdown(parameter_specs())


if __name__ == '__main__':  # regenerate: python -m pmsm_control.nodes.motor_sim_params yaml|markdown
    import sys

    print({'yaml': render_params_yaml, 'markdown': render_markdown_table}[sys.argv[1]](), end='')
