"""The soak's plan: fault kinds, a seeded schedule of faults and of scenario changes.

Pure (no ROS, no python-can). ``make_plan(settings)`` draws, from one seed, the
scenario (setpoint and load changes, operator disable/enable) and the faults: every
kind asked for at least once, spread over the run in a random order, plus further
faults of random kinds at ``rate`` per minute, so that faults overlap, come during
the recovery from others, and floods meet bus faults. Each fault kind has a
duration range and its parameters (docs/soak.md, "Fault kinds").
"""
from __future__ import annotations

import math
import random
from dataclasses import dataclass, field

from pmsm_control.config_errors import ConfigError

#: kind -> (category, duration range [s], what it is)
KINDS: dict[str, tuple[str, tuple[float, float], str]] = {
    'corrupt': ('bus traffic', (1.0, 4.0), 'random IDs, wrong DLCs, random payloads at up to 20 % of the traffic'),
    'drop': ('bus traffic', (1.0, 4.0), 'feedback and/or command frames lost with probability p'),
    'duplicate': ('bus traffic', (1.0, 4.0), 'feedback and/or command frames sent twice with probability p'),
    'delay': ('bus traffic', (1.0, 3.0), 'feedback and/or command frames delivered late'),
    'reorder': ('bus traffic', (1.0, 4.0), 'a frame delivered after the next one of its ID, with probability p'),
    'babble': ('bus traffic', (0.3, 1.5), 'a node sending one ID at the full load of the bus'),
    'bus_restart': ('bus', (0.2, 2.0), 'the bus server stopped (SIGKILL or SIGTERM) and started again'),
    'bus_off': ('bus', (0.1, 1.5), "the controller's CAN controller bus-off"),
    'kill_controller': ('processes', (0.1, 2.0), 'speed_controller SIGKILLed, restarted after the duration'),
    'kill_bridge': ('processes', (0.1, 2.0), 'drive_bridge SIGKILLed, restarted after the duration'),
    'kill_recorder': ('processes', (0.1, 1.0), 'mcap_recorder SIGKILLed, its log recovered, restarted'),
    'stop_controller': ('processes', (0.0, 1.5), 'speed_controller SIGSTOPped, SIGCONT after the duration'),
    'setpoint_flood': ('operator input', (0.5, 2.0), '/speed_ref at 10 kHz: NaN, inf, 1e300, -0.0'),
    'param_storm': ('operator input', (1.0, 3.0), 'random valid and invalid parameter sets at 100 Hz'),
    'overload': ('operator input', (0.2, 1.0), "load torque beyond the rating, against the rotation: 1.2-1.9 x the rated torque (half the drive's peak torque at i_max)"),
}
#: kinds whose recovery includes starting a process again
RESTARTS = ('kill_controller', 'kill_bridge', 'bus_restart')
FLOOD_RATE = 10_000.0      # Hz, setpoint flood
STORM_RATE = 100.0         # Hz, parameter storm
WARMUP = 4.0               # s of the clean loop before the first fault


@dataclass(frozen=True)
class Settings:
    """What the command line decides; ``validate()`` raises ConfigError naming the option."""

    duration: float = 60.0              # s of scenario
    seed: int = 0
    kinds: tuple[str, ...] = tuple(KINDS)
    rate: float = 6.0                   # further faults per minute, beyond one of each kind
    period: float = 2e-3                # s, control period
    recovery: float = 5.0               # s: speed back in band after a fault clears
    restart_recovery: float = 20.0      # s: ... after a fault that restarts a process
    band: float = 6.0                   # rad/s around the setpoint
    hold: float = 0.2                   # s in band that count as back
    bus_allowance: float = 0.025        # s: frames a lost part had put on the bus still arrive
    watchdog_factor: float = 2.0        # stop_controller lasts at least this x the longest watchdog

    def validate(self, longest_watchdog: float) -> None:
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ConfigError('--minutes', f'must be > 0, got {self.duration / 60:g}')
        for k in self.kinds:
            if k not in KINDS:
                raise ConfigError('--kinds', f'unknown fault kind {k!r} (known: {", ".join(KINDS)})')
        if not self.kinds:
            raise ConfigError('--kinds', 'no fault kind given')
        if not (math.isfinite(self.rate) and self.rate >= 0):
            raise ConfigError('--rate', f'must be >= 0 faults per minute, got {self.rate:g}')
        if not (math.isfinite(self.period) and 1e-4 <= self.period <= 0.1):
            raise ConfigError('--period', f'must be in [1e-4, 0.1] s, got {self.period:g}')
        for name, v in (('--recovery', self.recovery), ('--restart-recovery', self.restart_recovery),
                        ('--band', self.band), ('--hold', self.hold)):
            if name == '--hold' and not (math.isfinite(self.bus_allowance) and
                                         self.bus_allowance >= 0):
                raise ConfigError('--bus-allowance', f'must be >= 0, got {self.bus_allowance:g}')
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(name, f'must be > 0, got {v:g}')
        # the faults must fit: one of each kind after the warm-up, each followed by
        # its recovery, at least the longest duration apart on average
        tail = self.restart_recovery if set(self.kinds) & set(RESTARTS) else self.recovery
        room = self.duration - WARMUP - tail
        if room <= 0:
            raise ConfigError('--minutes/--seconds', f'{self.duration:g} s leave no room for faults: '
                              f'{WARMUP:g} s warm-up and {tail:g} s of recovery come first')
        slots = len(self.kinds) + self.rate * self.duration / 60.0
        if room / slots < 0.25:
            raise ConfigError('--rate', f'{slots:.0f} faults in {room:g} s is more than 4 per '
                              f'second: not a schedule the loop could be judged on')
        del longest_watchdog


@dataclass
class Fault:
    """One injected fault: ``start`` and ``end`` [s from the scenario's start], its
    kind's parameters; the runner fills in what really happened (wall times)."""

    kind: str
    start: float
    end: float
    params: dict = field(default_factory=dict)

    @property
    def category(self) -> str:
        return KINDS[self.kind][0]

    def as_dict(self) -> dict:
        return {'kind': self.kind, 'category': self.category, 'start': self.start,
                'end': self.end, 'params': self.params}


@dataclass
class Plan:
    faults: list[Fault]
    setpoints: list[tuple[float, float]]        # (t, rad/s)
    loads: list[tuple[float, float]]            # (t, N m)
    disables: list[tuple[float, float]]         # operator (~/disable at t0, ~/enable at t1)


SETPOINTS = (62.83, 31.42, 94.25, -62.83, 47.12)     # rad/s (600, 300, 900, -600, 450 r/min)
LOADS = (0.0, 0.5, 1.5, 3.0)                           # N m


def _params(kind: str, rng: random.Random, *, peak_torque: float, stop_min: float) -> dict:
    targets = rng.choice(('feedback', 'command', 'both'))
    if kind == 'corrupt':
        return {'fraction': rng.uniform(0.05, 0.2)}
    if kind in ('drop', 'duplicate', 'reorder'):
        return {'p': rng.uniform(0.05, 0.5), 'targets': targets}
    if kind == 'delay':
        return {'seconds': rng.uniform(0.001, 0.03), 'targets': targets}
    if kind == 'babble':
        # above every protocol ID (the loop's frames win arbitration) or below (none do)
        return {'id': rng.choice((rng.randrange(0x000, 0x100), rng.randrange(0x700, 0x800)))}
    if kind == 'bus_restart':
        return {'signal': rng.choice(('SIGKILL', 'SIGTERM'))}
    if kind == 'overload':
        # a magnitude: the runner applies it against the rotation, following the rotor
        # (a drag or a jam; an overhauling load this large drives the rotor past the
        # speed the voltage circle holds, docs/soak.md "Limits")
        return {'torque': 0.5 * peak_torque * rng.uniform(1.2, 1.9)}
    if kind == 'stop_controller':
        return {'min_duration': stop_min}
    if kind in ('setpoint_flood', 'param_storm'):
        return {'seed': rng.randrange(2**31),
                'rate': FLOOD_RATE if kind == 'setpoint_flood' else STORM_RATE}
    return {}


def make_plan(s: Settings, *, peak_torque: float, longest_watchdog: float) -> Plan:
    """The scenario and the faults of a run, all from ``s.seed``."""
    rng = random.Random(s.seed)
    stop_min = s.watchdog_factor * longest_watchdog
    tail = s.restart_recovery if set(s.kinds) & set(RESTARTS) else s.recovery
    last = s.duration - tail
    mandatory = list(s.kinds)
    rng.shuffle(mandatory)
    extra = int(round(s.rate * s.duration / 60.0))
    kinds = mandatory + [rng.choice(s.kinds) for _ in range(extra)]
    # the mandatory ones evenly spread with jitter, the others anywhere: overlaps happen
    n = len(mandatory)
    slot = (last - WARMUP) / n
    starts = [WARMUP + (i + rng.uniform(0.0, 0.7)) * slot for i in range(n)]
    starts += [rng.uniform(WARMUP, last) for _ in range(extra)]
    faults = []
    for kind, t in zip(kinds, starts):
        lo, hi = KINDS[kind][1]
        if kind == 'stop_controller':
            lo, hi = stop_min, max(hi, 2 * stop_min)
        d = rng.uniform(lo, hi)
        limit = s.restart_recovery if kind in RESTARTS else s.recovery
        # every fault clears with its recovery time left before the end
        d = max(min(d, s.duration - limit - t), min(lo, 0.05))
        faults.append(Fault(kind, t, t + d,
                            _params(kind, rng, peak_torque=peak_torque, stop_min=stop_min)))
    faults.sort(key=lambda f: f.start)
    setpoints = [(0.0, SETPOINTS[0])]
    t = rng.uniform(6.0, 12.0)
    while t < s.duration:
        setpoints.append((t, rng.choice([v for v in SETPOINTS if v != setpoints[-1][1]])))
        t += rng.uniform(6.0, 12.0)
    loads = [(0.0, 0.0)]
    t = rng.uniform(3.0, 8.0)
    while t < s.duration:
        loads.append((t, rng.choice([v for v in LOADS if v != loads[-1][1]])))
        t += rng.uniform(3.0, 8.0)
    disables = []
    t = rng.uniform(10.0, 25.0)
    while t + 1.5 < s.duration - s.recovery:
        disables.append((t, t + rng.uniform(0.3, 1.5)))
        t += rng.uniform(15.0, 30.0)
    return Plan(faults, setpoints, loads, disables)


def value_at(steps: list[tuple[float, float]], t: float) -> float:
    """The piecewise-constant value of ``steps`` at ``t``."""
    v = steps[0][1]
    for ts, x in steps:
        if ts > t:
            break
        v = x
    return v
