"""closed_loop's decisions before any process starts, and the nodes' parameter files.

``Setup(args)`` resolves the scenario, the files, the law and the command timing
(bad input: ConfigError, exit 2 before anything runs); ``Setup.params()`` writes the
parameter document of each node (motor_sim, drive_bridge, speed_controller, the
recorder) for the transport chosen. No ROS import.
"""
from __future__ import annotations

import dataclasses
import datetime
import math
from pathlib import Path

from pmsm_control.config_errors import ConfigError
from pmsm_control.node_params import params_document
from pmsm_control.realtime import MAX_PRIORITY

NODES = ('motor_sim', 'drive_bridge', 'speed_controller')
TRANSPORTS = ('inproc', 'remote')
VIRTUAL_CHANNEL = 'closed_loop'      # python-can virtual bus inside the drive_stack process
REALTIME_SWITCH_INTERVAL = 0.0001    # s, drive_stack's GIL switch interval in real time
# relative: the recorder resolves them in its namespace (the axis's); /clock is absolute
RECORDED = ['speed_ref', 'load_torque', 'drive/state', 'drive/command', 'speed', 'iq',
            'id', 'd1_hat', '/diagnostics', 'motor_sim/true_state', '/clock', 'joint_states',
            'speed_controller/observed']
#: in real time no topic of one message per sample: the recorder in another process
#: would make every such write cost the loop thread (nodes/observed.py); the
#: controller's batches carry what /speed, /iq, /id, /d1_hat and the drive's samples
#: and commands do, and analyze reads them in their place
REALTIME_RECORDED = ['speed_ref', 'load_torque', 'speed_controller/observed', '/diagnostics',
                     'motor_sim/true_state']
DEFAULT_SCENARIO = 'load_step_600'


def default_out() -> Path:
    return Path('out') / f"closed_loop-{datetime.datetime.now().strftime('%Y%m%d-%H%M%S')}"


class Axis:
    """One axis of a run: its namespace, CAN node ID, scenario and output directory
    (one axis: the root namespace, node ID 0, the output directory itself)."""

    def __init__(self, index: int, count: int, node_id: int, scenario: str, out: Path):
        self.index, self.count, self.node_id, self.scenario = index, count, node_id, scenario
        self.namespace = f'/axis{index}' if count > 1 else ''
        self.prefix = f'axis{index}_' if count > 1 else ''    # its processes' log names
        self.out = out / f'axis{index}' if count > 1 else out
        self.log_dir = out / 'logs'          # every process's log, axis-prefixed names


class Setup:
    """Everything decided before any process starts (bad input fails here, exit 2)."""

    def __init__(self, args, axis: Axis | None = None):
        from pmsm_control.control.registry import controller_class, load_gains_file, make_controller
        from pmsm_control.control.shaper import ShaperGains
        from pmsm_control.experiments.scenario import load_scenarios, select, true_motor
        from pmsm_control.model.params import load_motor_file
        from pmsm_control.config_files import package_config

        self.mode = args.mode
        self.transport = args.transport
        self.loop_path = args.loop
        from pmsm_control.realtime import MAX_PRIORITY, default_cpu
        if args.cpu == 'auto':
            # pinning buys latency in real time; in lockstep it only costs throughput
            # on a machine whose other work shares the CPU (docs/drive_stack.md)
            self.cpu = default_cpu() if args.mode == 'realtime' else None
        elif args.cpu == 'none':
            self.cpu = None
        else:
            try:
                self.cpu = int(args.cpu)
            except ValueError:
                raise ConfigError('--cpu', f"must be auto, none or a CPU number, got {args.cpu!r}") \
                    from None
        if not 0 <= args.realtime_priority <= MAX_PRIORITY:
            raise ConfigError('--realtime-priority', f'must be 0..{MAX_PRIORITY}, '
                                                     f'got {args.realtime_priority}')
        self.priority = args.realtime_priority if args.mode == 'realtime' else 0
        # the other Python threads of drive_stack (executor, watchdogs): SCHED_FIFO 1 in
        # real time, so that no other process preempts one of them holding the GIL
        # (benchmarks/bench_loop_tail.py: 11.7x -> 1.1x the bare loop's late wake-ups)
        self.thread_priority = getattr(args, 'thread_priority', 1) if self.priority else 0
        if not 0 <= self.thread_priority < max(self.priority, 1):
            raise ConfigError('--thread-priority', f'must be 0..{max(self.priority - 1, 0)} '
                              f'(below --realtime-priority), got {self.thread_priority}')
        self.scen_file = Path(args.scenarios) if args.scenarios else \
            package_config('scenarios/closed_loop.yaml')
        self.axis = axis or Axis(0, 1, 0, args.scenario or DEFAULT_SCENARIO,
                                 args.out or default_out())
        scenario = select(load_scenarios(self.scen_file), [self.axis.scenario])[0]
        from pmsm_control.experiments.cli import with_drive
        scenario = with_drive([scenario], args.drive, args.drive_seed)[0]
        self.drive = scenario.drive
        # Command timing. Real time: a synchronous drive's (motor_sim apply_at
        # next_period): whatever the transport's latency below Ts, every command acts
        # one period after its sample, and the controller's one-step predictor
        # compensates (docs/control.md). Lockstep: the scenario's computation_delay.
        # The offline run for the comparison gets the same delay and predictor.
        self.delay = 1 if args.mode == 'realtime' else scenario.computation_delay
        from pmsm_control.experiments.loop_compare import PREROLL
        # the pre-roll's enable acts one period later with the delay: one sample more
        self.k0 = PREROLL + self.delay
        self.scenario = dataclasses.replace(scenario, computation_delay=self.delay)
        self.gains_file = Path(args.gains) if args.gains else package_config('controllers.yaml')
        self.motor_file = Path(args.motor) if args.motor else package_config('motor.yaml')
        self.gains = load_gains_file(self.gains_file)
        self.motor, self.limits = load_motor_file(self.motor_file)
        self.cls = controller_class(args.controller)
        self.Ts = self.scenario.control_period
        mode = getattr(args, 'delay_compensation', 'scenario')
        # the node's value; the offline run gets what it resolves to with no misses
        self.compensation = ('true' if self.delay else 'false') if mode == 'scenario' else mode
        self.latch_miss = float(getattr(args, 'latch_miss', 0.0))
        self.latch_miss_seed = int(getattr(args, 'latch_miss_seed', 0))
        if not 0.0 <= self.latch_miss <= 1.0:
            raise ConfigError('--latch-miss', f'must be in [0, 1], got {self.latch_miss:g}')
        if not 0 <= self.latch_miss_seed < 2**31:
            raise ConfigError('--latch-miss-seed', f'must be in 0..2^31-1, '
                                                   f'got {self.latch_miss_seed}')
        offline = self.compensation == 'true' or (self.compensation == 'auto' and self.delay)
        self.controller = make_controller(args.controller, self.gains, self.motor, self.limits,
                                          self.Ts, delay_compensation=bool(offline))
        shaper = self.gains.get('shaper') or ShaperGains()
        self.shaper_tau = shaper.tau
        self.true_motor = true_motor(self.motor, self.scenario)
        # speed_controller's parameters of this law, and the scenario's live changes of
        # them (checked now: a bad name or value is exit 2 before anything starts)
        from pmsm_control.experiments.live_changes import check_changes, law_values
        self.law_values = law_values(self.cls.name or self.controller.name, self.controller,
                                     self.motor, self.limits, self.shaper_tau)
        self.changes = check_changes(self.scenario, self.law_values)
        if self.changes and not self.scenario.drive.is_ideal:
            raise ConfigError(f'scenarios.{self.scenario.name}.parameters',
                              'live changes are compared offline with the ideal drive only')
        for key, value in (('--startup-timeout', args.startup_timeout),
                           ('--stall-timeout', args.stall_timeout)):
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(key, f'must be > 0, got {value:g}')
        self.out = self.axis.out
        if self.out.exists() and any(self.out.iterdir()):
            raise ConfigError('--out', f'{self.out} exists and is not empty')
        self.namespace, self.node_id = self.axis.namespace, self.axis.node_id
        self.record = not args.no_record
        self.sim_clock_wanted = getattr(args, 'sim_clock', 'auto') != 'off'
        # One bus between processes (python-can-remote): every node in its own process
        # (transport remote), or several axes on one bus; else python-can's in-process bus.
        self.shared_bus = args.transport == 'remote' or getattr(args, 'bus', None) == 'remote'

    def drive_params(self) -> dict:
        """motor_sim's drive.* parameters: every value of the drive (so an inline or
        reseeded profile arrives as it is), over the profile of its name where there is
        one, else over ideal."""
        from pmsm_control.model.drive import named_profile
        values = self.drive.values()
        name = values.pop('drive.profile')
        try:
            named_profile(name)
        except ConfigError:
            name = 'ideal'
        return {'drive.profile': name, **values}

    def sim_clock(self) -> bool:
        """Whether motor_sim publishes /clock and the nodes follow it: one axis in
        lockstep (see params), unless ``--sim-clock off``."""
        return self.sim_clock_wanted and self.mode == 'lockstep' and self.axis.count == 1

    def recorded(self) -> list[str]:
        """The recorder's topics (/clock only where motor_sim publishes it; in real time
        only batched and occasional ones, REALTIME_RECORDED)."""
        if self.mode == 'realtime':
            return REALTIME_RECORDED
        return RECORDED if self.sim_clock() else [t for t in RECORDED if t != '/clock']

    def params(self, can_url: str | None = None) -> dict[str, dict]:
        """Parameter documents of the three nodes (and the recorder); ``can_url``: the
        python-can-remote server (transport remote), else the in-process virtual bus."""
        sc, lock = self.scenario, self.mode == 'lockstep'
        bus = {'interface': 'remote', 'channel': can_url} if can_url else \
            {'interface': 'virtual', 'channel': VIRTUAL_CHANNEL}
        bus['node_id'] = self.node_id
        motor_sim = {**bus, 'mode': self.mode,
                     'control_period': self.Ts, 'motor_file': str(self.motor_file.resolve()),
                     'load_torque': 0.0,                    # the pre-roll has no load
                     'lockstep.run_until': 0.0,            # held before sample 0
                     'stats_file': str((self.out / 'motor_sim_stats.json').resolve())}
        for name, factor in sc.plant.items():
            motor_sim[f'plant.{name}_scale'] = float(factor)
        motor_sim.update(self.drive_params())
        bridge = dict(bus)
        if self.priority:
            # the inverter is the clock: above the CAN reader, so that the reader's work on
            # a sample (the controller, the observers' topics) never delays a deadline on
            # the CPU (it may still hold the GIL: up to the switch interval)
            bridge['realtime_priority'] = self.priority
            motor_sim['realtime_priority'] = min(self.priority + 1, MAX_PRIORITY)
        motor_sim['apply_at'] = 'next_period' if self.delay else 'next_pwm'
        if self.latch_miss:
            motor_sim.update({'latch_miss': self.latch_miss,
                              'latch_miss_seed': self.latch_miss_seed})
        ctrl = dict(self.law_values)    # the law, its Ts, predictor, shaper, motor, limits
        # the node's predictor setting (auto stays auto; the offline run has what it
        # resolves to without misses)
        ctrl['delay_compensation'] = {'true': True, 'false': False}.get(self.compensation,
                                                                        self.compensation)
        if not lock:
            # Real time: no per-sample observer topic (/speed, /iq, /id, /d1_hat,
            # /joint_states, the composed loop's /drive/state and /drive/command): each
            # publish runs on the loop thread after the command, holding the GIL while the
            # inverter waits to take the command (bench_loop_tail.py full-best-quiet:
            # latency p99 0.99 -> 0.64 ms). The driver and the recorder read ~/observed.
            bridge['publish_observed'] = ctrl['publish_observed'] = False
        if lock:
            # Wall-clock watchdogs mean nothing while the simulated clock holds (and a
            # command timeout costs a disabled period after it, docs/drive_bridge.md):
            # longer than any hold of a loaded machine.
            bridge.update(command_timeout=30.0, feedback_timeout=30.0)
            ctrl['state_timeout'] = 10.0
            # and motor_sim waits as long for an answer before it runs a period without
            # one (which voids the comparison): 200 resends of 0.1 s, the stall timeout's
            # 20 s, not 0.6 s (a fresh clone's make test, remote transport, once stalled
            # past that)
            motor_sim['lockstep.max_resends'] = 200
        # One axis in lockstep: motor_sim publishes /clock at t = k Ts and the nodes (and
        # the log) follow it. /clock is absolute, one per ROS graph, while each axis's
        # lockstep loop keeps its own sample clock: with several axes their /clock
        # messages would interleave, so they run (and log) on the wall clock instead.
        sim_clock = self.sim_clock()
        motor_sim['publish_clock'] = sim_clock
        if sim_clock:
            bridge['use_sim_time'] = ctrl['use_sim_time'] = True
        ns = self.namespace
        docs = {'motor_sim': params_document('motor_sim', motor_sim, ns),
                'drive_bridge': params_document('drive_bridge', bridge, ns),
                'speed_controller': params_document('speed_controller', ctrl, ns)}
        if self.record:
            docs['mcap_recorder'] = params_document('mcap_recorder', {
                'output': str((self.out / 'log').resolve()), 'topics': self.recorded(),
                'use_sim_time': sim_clock}, ns)
        return docs
