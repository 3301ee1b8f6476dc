"""closed_loop: the main job. The real nodes, one scenario over CAN, log and report.

    make demo        # = tools/run-local install/pmsm_control/lib/pmsm_control/closed_loop
    closed_loop [--scenarios FILE] [--scenario NAME] [--mode lockstep|realtime]
                [--transport inproc|remote] [--cpu auto|none|N] [--realtime-priority P]
                [--drive PROFILE] [--drive-seed N]
                [--axes N [--node-ids 0,1,..]] [--bus virtual|remote] [--out DIR]

It starts the installed nodes with this process's environment plus
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST: with ``--transport inproc`` (default)
speed_controller, drive_bridge and motor_sim composed in one drive_stack process on
python-can's virtual bus (controller and bridge connected intra-process,
nodes/drive_stack.py); with ``--transport remote`` each in its own process and a
python-can-remote server on 127.0.0.1 (a free port) as the bus; and mcap_recorder in
its own process. It drives /speed_ref and /load_torque from the scenario's piecewise
functions at the simulated time (lockstep: motor_sim holds before each breakpoint
sample until the new values are acknowledged, experiments/loop_compare.py; real
time: by the wall clock); waits for the end; disables the drive and stops every
process (SIGINT); and writes into the output directory the MCAP log (log/), the
trace CSV (the offline simulator's columns), the offline simulator's trace for the
same scenario, and a report (report.md, report.json) with the metrics of both.
A node that dies or does not come up in time ends the run with one line and exit 2.
``--drive PROFILE`` (default: the scenario's ``drive:``, ideal without one) puts that
drive (model/drive.py) into motor_sim: the loop then runs on what it measures, and
the offline run uses the same drive and seed from the same sample index.
``--axes N``: N such loops in namespaces /axis0.. with node IDs 0.. on one
python-can-remote bus, each in its own thread here; one axis that fails ends only
itself (the others run on and report; then exit 2). See docs/closed_loop.md.
"""
from __future__ import annotations

import os
import sys
import threading
from pathlib import Path

from pmsm_control.bringup.orchestration import LoopError, run_loop, shut_down, start_nodes
from pmsm_control.bringup.processes import Bringup, BringupError, child_env
from pmsm_control.bringup.report import finish, write_axes_summary
from pmsm_control.bringup.run_setup import (DEFAULT_SCENARIO, TRANSPORTS, Axis, Setup,
                                            default_out)

MAX_AXES = 8
#: --axes N without --scenario: axis i runs the i-th (cyclically); setpoints and loads differ
DEFAULT_AXIS_SCENARIOS = (DEFAULT_SCENARIO, 'load_step_300')
from pmsm_control.config_errors import EXIT_BAD_INPUT, ArgumentParser, ConfigError


def parse_args(argv):
    p = ArgumentParser(prog='closed_loop', description=__doc__.split('\n')[0])
    p.add_argument('--scenarios', help='scenario file (default: config/scenarios/closed_loop.yaml)')
    p.add_argument('--scenario',
                   help=f'scenario name, or one per axis comma-separated (default: '
                        f'{DEFAULT_SCENARIO}; with --axes 2: {",".join(DEFAULT_AXIS_SCENARIOS)})')
    p.add_argument('--axes', type=int, default=1,
                   help='axes, each a complete loop in namespace /axisI on one CAN bus '
                        f'(1..{MAX_AXES}; default: %(default)s: the root namespace)')
    p.add_argument('--node-ids', help='CAN node ID of each axis, comma-separated '
                                      '(default: 0, 1, ...; the same ID twice is refused)')
    p.add_argument('--bus', choices=('virtual', 'remote'),
                   help="virtual: python-can's in-process bus (one axis, inproc; the "
                        'default then); remote: one python-can-remote bus on 127.0.0.1 '
                        'shared by every process (the default for several axes)')
    p.add_argument('--mode', choices=('lockstep', 'realtime'), default='lockstep')
    p.add_argument('--transport', choices=TRANSPORTS, default='inproc',
                   help='inproc: the three nodes composed in one drive_stack process on '
                        "python-can's virtual bus; remote: one process per node over "
                        'python-can-remote (default: %(default)s)')
    p.add_argument('--loop', choices=('direct', 'messages'), default='direct',
                   help='inproc: the controller called by the bridge with typed samples, or '
                        "with loop messages (drive_stack --loop; a benchmark baseline) "
                        '(default: %(default)s)')
    p.add_argument('--cpu', default='auto',
                   help="inproc: the CPU drive_stack runs on ('auto': in realtime mode the "
                        "highest of this process's CPUs if it has several, in lockstep not "
                        "pinned; 'none': not pinned; or a number)")
    p.add_argument('--realtime-priority', type=int, default=50,
                   help='realtime mode: SCHED_FIFO priority of the inverter clock and the CAN '
                        'reader (0: off; refused without root/CAP_SYS_NICE: a warning in the '
                        'node log) (default: %(default)s)')
    p.add_argument('--drive', metavar='PROFILE',
                   help="motor_sim's drive: a name of config/drives/ (ideal, servo_2500) or a "
                        "profile file (default: the scenario's drive:, else ideal)")
    p.add_argument('--drive-seed', type=int, metavar='N',
                   help="seed of the drive's noise (default: the profile's)")
    p.add_argument('--delay-compensation', choices=('scenario', 'auto', 'true', 'false'),
                   default='scenario',
                   help="the controller's predictor: scenario (true where the drive is "
                        "delayed, else false), auto (from the drive's applied reports), true "
                        'or false (default: %(default)s)')
    p.add_argument('--latch-miss', type=float, default=0.0,
                   help="motor_sim's latch_miss: probability per period that the update at "
                        "the period's start misses its command (default: %(default)s)")
    p.add_argument('--latch-miss-seed', type=int, default=0,
                   help="motor_sim's latch_miss_seed (default: %(default)s)")
    p.add_argument('--thread-priority', type=int, default=1,
                   help='realtime mode, inproc: SCHED_FIFO priority of the other Python threads '
                        'of drive_stack (executor, watchdogs), below --realtime-priority, so '
                        "that no other process preempts one of them while it holds the GIL "
                        '(0: normal scheduling) (default: %(default)s)')
    p.add_argument('--out', type=Path, help='output directory (default: out/closed_loop-<time>)')
    p.add_argument('--controller', default='bntsmc_ftdo', help='control law (default: %(default)s)')
    p.add_argument('--gains', help='gains file (default: config/controllers.yaml)')
    p.add_argument('--motor', help='motor file (default: config/motor.yaml)')
    p.add_argument('--no-record', action='store_true', help='do not start mcap_recorder')
    p.add_argument('--sim-clock', choices=('auto', 'off'), default='auto',
                   help="auto: one axis in lockstep runs on simulated time (motor_sim "
                        "publishes /clock, the nodes and the log follow it); off: the wall "
                        "clock (a benchmark baseline; analyze then needs --sample-period) "
                        '(default: %(default)s)')
    p.add_argument('--startup-timeout', type=float, default=90.0,
                   help='s for every node to come up (default: %(default)s)')
    p.add_argument('--stall-timeout', type=float, default=20.0,
                   help='s without progress before the run is abandoned (default: %(default)s)')
    return p.parse_args(argv)


def axes_of(args) -> list[Axis]:
    """The axes of the run (``--axes``, ``--node-ids``, ``--scenario``, ``--bus``);
    ConfigError before anything starts, e.g. two axes with one node ID."""
    from pmsm_control.drive_can.protocol import DriveProtocol
    n = args.axes
    if not 1 <= n <= MAX_AXES:
        raise ConfigError('--axes', f'must be 1..{MAX_AXES}, got {n}')
    names = [x.strip() for x in args.scenario.split(',')] if args.scenario else \
        [DEFAULT_AXIS_SCENARIOS[i % len(DEFAULT_AXIS_SCENARIOS)] for i in range(n)]
    if len(names) not in (1, n) or not all(names):
        raise ConfigError('--scenario', f'one scenario name, or one per axis ({n}), '
                                        f'comma-separated; got {args.scenario!r}')
    if args.node_ids is None:
        ids = list(range(n))
    else:
        try:
            ids = [int(x) for x in args.node_ids.split(',')]
        except ValueError:
            raise ConfigError('--node-ids', f'integers, comma-separated; got '
                                            f'{args.node_ids!r}') from None
    if len(ids) != n:
        raise ConfigError('--node-ids', f'one per axis ({n}), got {len(ids)}')
    top = DriveProtocol().max_node_id
    for i, a in enumerate(ids):
        if not 0 <= a <= top:
            raise ConfigError('--node-ids', f'/axis{i}: node ID {a} outside 0..{top}')
        if a in ids[:i]:
            raise ConfigError('--node-ids', (
                f'/axis{ids.index(a)} and /axis{i} both have node ID {a} on one CAN bus: '
                f'each would take the other\'s frames for its own; give every axis its own '
                f'node ID'))
    if args.bus is None:
        args.bus = 'remote' if n > 1 or args.transport == 'remote' else 'virtual'
    if args.bus == 'virtual' and (n > 1 or args.transport == 'remote'):
        raise ConfigError('--bus', "virtual is python-can's bus inside one process: several "
                                   'axes, or one process per node, need remote')
    out = args.out or default_out()
    if n > 1 and out.exists() and any(out.iterdir()):
        raise ConfigError('--out', f'{out} exists and is not empty')
    return [Axis(i, n, ids[i], names[i % len(names)], out) for i in range(n)]


class AxisRun:
    """One axis's run in its own thread: its nodes' driver, result or failure."""

    def __init__(self, setup: Setup, view, driver, args):
        self.setup, self.view, self.driver, self.args = setup, view, driver, args
        self.wall = None
        self.codes: dict = {}
        self.error: str | None = None
        self.thread = threading.Thread(target=self._run, name=f'axis{setup.axis.index}',
                                       daemon=True)

    @property
    def label(self) -> str:
        return self.setup.namespace or 'axis'

    def _run(self) -> None:
        s, a = self.setup, self.args
        started = (lambda: print(f'{s.namespace}: nodes up, running {s.scenario.name}',
                                 flush=True)) if s.namespace else None
        try:
            self.wall = run_loop(s, self.view, self.driver, a.startup_timeout,
                                 a.stall_timeout, on_start=started)
        except (BringupError, LoopError) as exc:
            self.error = str(exc)
        finally:
            # this axis's processes stop now, whatever the others do (not the shared bus)
            self.codes = shut_down(self.view, server=len(self.args.axes_list) == 1)


def main(argv=None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    try:
        args.axes_list = axes_of(args)
        setups = [Setup(args, axis) for axis in args.axes_list]
    except ConfigError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    several = len(setups) > 1
    out = setups[0].out.parent if several else setups[0].out
    for s in setups:
        s.out.mkdir(parents=True, exist_ok=True)
    # This process's own node (the scenario driver) stays on this machine too, not
    # only its children: discovery is read from the environment at rclpy.init().
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    env = child_env({'ROS_LOG_DIR': str((out / 'logs' / 'ros').resolve())})
    # This process only (the nodes keep Fast DDS's defaults): a 5 ms heartbeat, so that
    # a breakpoint's acknowledgement takes milliseconds, not the default 3 s (the file
    # says why). A profile the user chose is left alone.
    if 'FASTRTPS_DEFAULT_PROFILES_FILE' not in os.environ:
        from pmsm_control.config_files import package_config
        os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(
            package_config('fastdds_closed_loop_driver.xml'))
    runs: list[AxisRun] = []
    try:
        with Bringup(out / 'logs', env) as b:
            if several:
                b.start_can_server()               # the one bus of every axis
            views = [b.view(s.axis.prefix) for s in setups]
            try:
                for s, v in zip(setups, views):
                    start_nodes(s, v)
            except BringupError:
                b.stop_all()
                raise
            try:
                rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
                from pmsm_control.bringup.driver import Driver
                runs = [AxisRun(s, v, Driver(s.namespace), args) for s, v in zip(setups, views)]
                for r in runs:
                    r.thread.start()
                for r in runs:
                    while r.thread.is_alive():
                        r.thread.join(0.1)
            finally:
                for r in runs:
                    if r.thread.is_alive() or not r.codes:
                        r.codes = shut_down(r.view, server=not several)
                if several and b.get('can_server') is not None:
                    b.stop('can_server')
            results = [(r, r.driver.all_rows(), r.driver.answered()) for r in runs]
    except BringupError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print('error: interrupted; every process stopped', file=sys.stderr)
        return 130
    finally:
        for r in runs:
            r.driver.close()
        if rclpy.ok():
            rclpy.try_shutdown()
    docs = []
    for r, rows, answered in results:
        if r.error is None:
            docs.append(finish(r.setup, rows, answered, r.wall, r.codes))
            _print_axis(docs[-1], r.setup, r.wall, several)
    failed = [r for r, *_ in results if r.error is not None]
    if several:
        summary = write_axes_summary(out, [r for r, *_ in results], docs)
        print(f'  axes summary: {summary}')
    for r in failed:
        print(f'error: {r.setup.namespace + ": " if several else ""}{r.error}', file=sys.stderr)
    return EXIT_BAD_INPUT if failed else 0


def _print_axis(doc: dict, setup: Setup, wall: float, several: bool) -> None:
    c = doc['comparison']
    head = f'{setup.namespace} (node ID {setup.node_id}) ' if several else ''
    print(f"{head}closed loop {doc['scenario']} ({doc['mode']}, {doc['transport']}, "
          f"{doc['controller']}): {doc['samples']} "
          f"samples in {wall:.2f} s wall ({doc['periods_per_s']:.0f} periods/s)")
    print(f"  speed vs offline simulator: RMS {c['speed_rms']:.3g} rad/s, max "
          f"{c['speed_max_abs']:.3g} rad/s; drive disabled at the end: "
          f"{'yes' if doc['drive_disabled_at_end'] else 'NO'}")
    st = doc['status']
    print(f"  run status: {st['closed_loop']['status']} (offline: {st['offline']['status']}); "
          f"{st['closed_loop']['reason']}")
    for note in doc['notes']:
        print(f'  note: {note}')
    for key, path in doc['files'].items():
        print(f'  {key}: {path}')


if __name__ == '__main__':
    sys.exit(main())
