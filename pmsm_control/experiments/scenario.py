"""Experiment scenarios: what the simulated drive is asked to do (docs/DESIGN.md).

A scenario file (config/scenarios/*.yaml) holds ``defaults`` and a list of
``scenarios``. Each scenario gives

- ``speed_ref``: the speed setpoint omega* [rad/s] as piecewise-constant
  breakpoints ``[[t, value], ...]`` (the value holds from t until the next
  breakpoint; the first breakpoint is at t = 0). The reference shaper turns it
  into the smooth (omega*, d omega*/dt, d^2 omega*/dt^2) the control laws need.
- ``load_torque``: T_L [N m], piecewise constant in the same way (eq. 3).
- ``plant``: optional factors on the *true* plant's MotorParams, e.g.
  ``{Phi: 1.3}`` for the paper's +30 % rotor flux run (``L`` scales L_d and L_q).
  The controllers keep the nominal model; only the simulated motor changes.
- ``duration`` [s] and ``control_period`` Ts [s] (the paper samples at 0.1 ms).
- ``computation_delay``: 0 (default; the command of sample k acts over
  [t_k, t_{k+1}), DESIGN.md) or 1 (a real digital drive: it acts over
  [t_{k+1}, t_{k+2})), in control periods; may also be given in ``defaults``.
- ``paper``: optional figures the paper reports for this scenario, as
  ``{metric_key: {controller: value}}``, printed beside the simulated ones.
- ``expect``: optional, ``ok`` (also in ``defaults``): every controller must give
  this scenario the run status ``ok`` (experiments/metrics.py, ``run_status``);
  ``experiment`` exits 1 when one does not.
- ``drive``: optional (also in ``defaults``), the drive between law and plant
  (model/drive.py): a profile name of config/drives/ (``servo_2500``), a profile
  file, or a mapping of inline values (``{profile: servo_2500, current: {noise:
  0.05}}``; without ``profile`` over ``ideal``). Default: ``ideal``.
- ``parameters``: optional live changes of the controller's parameters, as
  ``[[t, {name: value, ...}], ...]`` with speed_controller's parameter names
  (``bntsmc.c1``, ``ftdo.L1``, ``motor.Phi``, ...; docs/speed_controller.md): set on
  the running law at t and taken over bumplessly (control/bumpless.py) from the first
  sample with k Ts >= t, as ``ros2 param set`` does on the node. closed_loop sets
  them on the running speed_controller (lockstep: while motor_sim holds before that
  sample); offline, experiments/live_changes.py runs such a scenario (``simulate``
  refuses it). 0 < t < duration, strictly increasing; the names and values are
  checked where the law is known (closed_loop's set-up).

``load_scenarios(path)`` parses and validates a file; any bad value raises
``ConfigError`` whose key is the dotted path of the value (e.g.
``scenarios.step_600.speed_ref[1]``), so CLIs report it in one line.
"""
from __future__ import annotations

import bisect
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from pmsm_control.config_errors import ConfigError, check_number, load_yaml_mapping
from pmsm_control.experiments.metrics import METRIC_KEYS  # ``paper:`` entries use these
from pmsm_control.model.drive import IDEAL, DriveProfile, resolve as resolve_drive
#: Controller names of control/registry.py (docs/DESIGN.md).
CONTROLLER_NAMES = ('pi', 'bc_ndo', 'ntsmc_do', 'bntsmc', 'bntsmc_ftdo')
#: MotorParams fields a scenario may scale (n_p is an integer: not scalable), and L.
PLANT_FACTORS = ('R_s', 'L_d', 'L_q', 'L', 'Phi', 'J', 'B')

_SCENARIO_KEYS = ('name', 'description', 'duration', 'control_period', 'computation_delay',
                  'speed_ref', 'load_torque', 'plant', 'paper', 'expect', 'drive',
                  'parameters')
_DEFAULT_KEYS = ('duration', 'control_period', 'computation_delay', 'expect', 'drive')
#: what a scenario may expect of its runs (``expect:``)
EXPECTATIONS = ('ok',)
#: computation delays the simulator models, in control periods
COMPUTATION_DELAYS = (0, 1)
_NAME_RE = re.compile(r'^[A-Za-z0-9_.-]+$')   # names become file names of traces/plots


@dataclass(frozen=True)
class Piecewise:
    """A piecewise-constant signal: ``values[i]`` holds on [times[i], times[i+1])."""

    times: tuple[float, ...]
    values: tuple[float, ...]

    def __call__(self, t: float) -> float:
        i = bisect.bisect_right(self.times, t) - 1
        return self.values[max(i, 0)]

    @staticmethod
    def constant(value: float) -> 'Piecewise':
        return Piecewise((0.0,), (float(value),))


@dataclass(frozen=True)
class Scenario:
    """One closed-loop experiment (see module docstring); SI units."""

    name: str
    duration: float
    control_period: float
    speed_ref: Piecewise
    load_torque: Piecewise
    plant: Mapping[str, float] = field(default_factory=dict)
    paper: Mapping[str, Mapping[str, float]] = field(default_factory=dict)
    description: str = ''
    computation_delay: int = 0     # control periods between a sample and its command acting
    expect: str | None = None      # 'ok': every run must have run status ok (or None)
    drive: DriveProfile = IDEAL    # sensors, inverter and mechanics of the drive (model/drive.py)
    #: live parameter changes of the controller: ((t, {name: value}), ...), t increasing
    parameters: tuple[tuple[float, Mapping[str, Any]], ...] = ()

    @property
    def steps(self) -> int:
        """Number of control periods simulated."""
        return int(round(self.duration / self.control_period))


def _check_piecewise(key: str, raw: Any, duration: float) -> Piecewise:
    if isinstance(raw, (int, float)) and not isinstance(raw, bool):
        return Piecewise.constant(check_number(key, raw))   # a constant is allowed
    if not isinstance(raw, list) or not raw:
        raise ConfigError(key, f'must be a non-empty list of [t, value] breakpoints, got {raw!r}')
    times, values = [], []
    for i, point in enumerate(raw):
        pkey = f'{key}[{i}]'
        if not isinstance(point, list) or len(point) != 2:
            raise ConfigError(pkey, f'must be a pair [t, value], got {point!r}')
        t = check_number(pkey, point[0], minimum=0.0)
        v = check_number(pkey, point[1])
        if i == 0 and t != 0.0:
            raise ConfigError(pkey, f'the first breakpoint must be at t = 0, got t = {t:g}')
        if times and t <= times[-1]:
            raise ConfigError(pkey, f'breakpoints must be sorted by strictly increasing t '
                                    f'({t:g} after {times[-1]:g})')
        if t >= duration:
            raise ConfigError(pkey, f'breakpoint t = {t:g} lies beyond the duration {duration:g} s')
        times.append(t)
        values.append(v)
    return Piecewise(tuple(times), tuple(values))


def _check_plant(key: str, raw: Any) -> dict[str, float]:
    if raw is None:
        return {}
    if not isinstance(raw, dict):
        raise ConfigError(key, f'must be a mapping of parameter factors, got {raw!r}')
    out = {}
    for name, factor in raw.items():
        if name not in PLANT_FACTORS:
            raise ConfigError(f'{key}.{name}', f'unknown plant parameter '
                                               f'(known: {", ".join(PLANT_FACTORS)})')
        out[name] = check_number(f'{key}.{name}', factor, minimum=0.0, strict=True)
    if 'L' in out and ('L_d' in out or 'L_q' in out):
        raise ConfigError(f'{key}.L', 'give either L or L_d/L_q, not both')
    return out


def _check_parameters(key: str, raw: Any, duration: float) -> tuple:
    if raw is None:
        return ()
    if not isinstance(raw, list) or not raw:
        raise ConfigError(key, f'must be a non-empty list of [t, {{name: value}}] changes, '
                               f'got {raw!r}')
    out: list[tuple[float, dict]] = []
    for i, point in enumerate(raw):
        pkey = f'{key}[{i}]'
        if not isinstance(point, list) or len(point) != 2 or not isinstance(point[1], dict) \
                or not point[1]:
            raise ConfigError(pkey, f'must be a pair [t, {{name: value, ...}}], got {point!r}')
        t = check_number(pkey, point[0], minimum=0.0, strict=True)
        if t >= duration:
            raise ConfigError(pkey, f'change at t = {t:g} lies beyond the duration {duration:g} s')
        if out and t <= out[-1][0]:
            raise ConfigError(pkey, f'changes must be sorted by strictly increasing t '
                                    f'({t:g} after {out[-1][0]:g})')
        for name, value in point[1].items():
            if not isinstance(name, str) or not isinstance(value, (bool, int, float, str)):
                raise ConfigError(f'{pkey}.{name}', f'must be a parameter name with a number, '
                                                    f'bool or string value, got {value!r}')
        out.append((t, dict(point[1])))
    return tuple(out)


def _check_paper(key: str, raw: Any) -> dict[str, dict[str, float]]:
    if raw is None:
        return {}
    if not isinstance(raw, dict):
        raise ConfigError(key, f'must be a mapping metric -> {{controller: value}}, got {raw!r}')
    out: dict[str, dict[str, float]] = {}
    for metric, by_ctrl in raw.items():
        mkey = f'{key}.{metric}'
        if metric not in METRIC_KEYS:
            raise ConfigError(mkey, f'unknown metric (known: {", ".join(METRIC_KEYS)})')
        if not isinstance(by_ctrl, dict):
            raise ConfigError(mkey, f'must be a mapping controller -> value, got {by_ctrl!r}')
        out[metric] = {}
        for ctrl, value in by_ctrl.items():
            if ctrl not in CONTROLLER_NAMES:
                raise ConfigError(f'{mkey}.{ctrl}', f'unknown controller '
                                                    f'(known: {", ".join(CONTROLLER_NAMES)})')
            out[metric][ctrl] = check_number(f'{mkey}.{ctrl}', value)
    return out


def _check_delay(key: str, raw: Any) -> int:
    # bool is an int in Python: "true" is no number of periods
    if isinstance(raw, bool) or not isinstance(raw, int) or raw not in COMPUTATION_DELAYS:
        raise ConfigError(key, f'must be 0 or 1 (control periods), got {raw!r}')
    return raw


def _check_expect(key: str, raw: Any) -> str | None:
    if raw is None or raw in EXPECTATIONS:
        return raw
    raise ConfigError(key, f'must be {" or ".join(EXPECTATIONS)} (the run status every '
                           f'controller must reach), got {raw!r}')


def _check_defaults(raw: Any) -> dict[str, Any]:
    if raw is None:
        return {}
    if not isinstance(raw, dict):
        raise ConfigError('defaults', f'must be a mapping, got {raw!r}')
    for k in raw:
        if k not in _DEFAULT_KEYS:
            raise ConfigError(f'defaults.{k}', f'unknown key (known: {", ".join(_DEFAULT_KEYS)})')
    checks = {'computation_delay': _check_delay, 'expect': _check_expect,
              'drive': lambda key, v: resolve_drive(v, key)}
    return {k: checks[k](f'defaults.{k}', v) if k in checks
            else check_number(f'defaults.{k}', v, minimum=0.0, strict=True) for k, v in raw.items()}


def parse_scenario(raw: Any, index: int, defaults: Mapping[str, float]) -> Scenario:
    """Validate one entry of ``scenarios:``; keys are ``scenarios.<name>.<key>``."""
    if not isinstance(raw, dict):
        raise ConfigError(f'scenarios[{index}]', f'must be a mapping, got {raw!r}')
    name = raw.get('name')
    if name is None:
        raise ConfigError(f'scenarios[{index}].name', 'missing key')
    if not isinstance(name, str) or not _NAME_RE.match(name):
        raise ConfigError(f'scenarios[{index}].name',
                          f'must be a string of letters, digits, "_", "." or "-", got {name!r}')
    key = f'scenarios.{name}'
    for k in raw:
        if k not in _SCENARIO_KEYS:
            raise ConfigError(f'{key}.{k}', f'unknown key (known: {", ".join(_SCENARIO_KEYS)})')
    merged = {**defaults, **{k: raw[k] for k in _DEFAULT_KEYS if k in raw and k != 'drive'}}
    drive = resolve_drive(raw['drive'], f'{key}.drive') if 'drive' in raw else \
        defaults.get('drive', IDEAL)
    for k in ('duration', 'control_period', 'speed_ref', 'load_torque'):
        if k not in merged and k not in raw:
            raise ConfigError(f'{key}.{k}', 'missing key')
    duration = check_number(f'{key}.duration', merged['duration'], minimum=0.0, strict=True)
    period = check_number(f'{key}.control_period', merged['control_period'], minimum=0.0, strict=True)
    if period > duration:
        raise ConfigError(f'{key}.control_period',
                          f'must not exceed the duration ({period:g} s > {duration:g} s)')
    delay = _check_delay(f'{key}.computation_delay', merged.get('computation_delay', 0))
    description = raw.get('description', '')
    if not isinstance(description, str):
        raise ConfigError(f'{key}.description', f'must be a string, got {description!r}')
    return Scenario(
        name=name, duration=duration, control_period=period,
        speed_ref=_check_piecewise(f'{key}.speed_ref', raw['speed_ref'], duration),
        load_torque=_check_piecewise(f'{key}.load_torque', raw['load_torque'], duration),
        plant=_check_plant(f'{key}.plant', raw.get('plant')),
        paper=_check_paper(f'{key}.paper', raw.get('paper')),
        description=description, computation_delay=delay,
        expect=_check_expect(f'{key}.expect', merged.get('expect')), drive=drive,
        parameters=_check_parameters(f'{key}.parameters', raw.get('parameters'), duration))


def parse_scenarios(data: Mapping[str, Any]) -> list[Scenario]:
    """Validate a whole scenario document (the YAML top-level mapping)."""
    for k in data:
        if k not in ('defaults', 'scenarios'):
            raise ConfigError(k, 'unknown section (known: defaults, scenarios)')
    defaults = _check_defaults(data.get('defaults'))
    raw = data.get('scenarios')
    if raw is None:
        raise ConfigError('scenarios', 'missing key')
    if not isinstance(raw, list) or not raw:
        raise ConfigError('scenarios', f'must be a non-empty list, got {raw!r}')
    out, seen = [], set()
    for i, entry in enumerate(raw):
        sc = parse_scenario(entry, i, defaults)
        if sc.name in seen:
            raise ConfigError(f'scenarios[{i}].name', f'duplicate scenario name {sc.name!r}')
        seen.add(sc.name)
        out.append(sc)
    return out


def load_scenarios(path: str | Path) -> list[Scenario]:
    """Read and validate a scenario file; errors name the file or the key."""
    return parse_scenarios(load_yaml_mapping(path))


def true_motor(nominal, scenario: Scenario):
    """The simulated plant's MotorParams: nominal scaled by ``scenario.plant``."""
    return nominal.scaled(**scenario.plant) if scenario.plant else nominal


def select(scenarios: list[Scenario], names: list[str] | None) -> list[Scenario]:
    """Scenarios in file order, restricted to ``names`` (unknown name: ConfigError)."""
    if not names:
        return list(scenarios)
    known = {s.name for s in scenarios}
    for n in names:
        if n not in known:
            raise ConfigError('--only', f'unknown scenario {n!r} (known: {", ".join(sorted(known))})')
    return [s for s in scenarios if s.name in names]


__all__ = ['Piecewise', 'Scenario', 'load_scenarios', 'parse_scenarios', 'parse_scenario',
           'true_motor', 'select', 'METRIC_KEYS', 'CONTROLLER_NAMES', 'PLANT_FACTORS',
           'COMPUTATION_DELAYS', 'EXPECTATIONS']
