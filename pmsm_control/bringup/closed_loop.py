"""closed_loop: the main job. The real nodes, one scenario over CAN, log and report.

    make demo        # = tools/run-local install/pmsm_control/lib/pmsm_control/closed_loop
    closed_loop [--scenarios FILE] [--scenario NAME] [--mode lockstep|realtime]
                [--transport inproc|remote] [--cpu auto|none|N] [--realtime-priority P]
                [--drive PROFILE] [--drive-seed N] [--out DIR]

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
See docs/closed_loop.md.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

from pmsm_control.bringup.orchestration import LoopError, run_loop, shut_down, start_nodes
from pmsm_control.bringup.processes import Bringup, BringupError, child_env
from pmsm_control.bringup.report import finish
from pmsm_control.bringup.run_setup import DEFAULT_SCENARIO, TRANSPORTS, Setup
from pmsm_control.config_errors import EXIT_BAD_INPUT, ArgumentParser, ConfigError


def parse_args(argv):
    p = ArgumentParser(prog='closed_loop', description=__doc__.split('\n')[0])
    p.add_argument('--scenarios', help='scenario file (default: config/scenarios/closed_loop.yaml)')
    p.add_argument('--scenario', default=DEFAULT_SCENARIO,
                   help='scenario name (default: %(default)s)')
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
    p.add_argument('--out', type=Path, help='output directory (default: out/closed_loop-<time>)')
    p.add_argument('--controller', default='bntsmc_ftdo', help='control law (default: %(default)s)')
    p.add_argument('--gains', help='gains file (default: config/controllers.yaml)')
    p.add_argument('--motor', help='motor file (default: config/motor.yaml)')
    p.add_argument('--no-record', action='store_true', help='do not start mcap_recorder')
    p.add_argument('--startup-timeout', type=float, default=90.0,
                   help='s for every node to come up (default: %(default)s)')
    p.add_argument('--stall-timeout', type=float, default=20.0,
                   help='s without progress before the run is abandoned (default: %(default)s)')
    return p.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    try:
        setup = Setup(args)
    except ConfigError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    setup.out.mkdir(parents=True, exist_ok=True)
    # This process's own node (the scenario driver) stays on this machine too, not
    # only its children: discovery is read from the environment at rclpy.init().
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    env = child_env({'ROS_LOG_DIR': str((setup.out / 'logs' / 'ros').resolve())})
    # This process only (the nodes keep Fast DDS's defaults): a 5 ms heartbeat, so that
    # a breakpoint's acknowledgement takes milliseconds, not the default 3 s (the file
    # says why). A profile the user chose is left alone.
    if 'FASTRTPS_DEFAULT_PROFILES_FILE' not in os.environ:
        from pmsm_control.config_files import package_config
        os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(
            package_config('fastdds_closed_loop_driver.xml'))
    drv = None
    try:
        with Bringup(setup.out / 'logs', env) as b:
            start_nodes(setup, b)
            try:
                rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
                from pmsm_control.bringup.driver import Driver
                drv = Driver()
                wall = run_loop(setup, b, drv, args.startup_timeout, args.stall_timeout)
            finally:
                codes = shut_down(b)          # in this order on every path
            rows, d1 = drv.all_rows(), list(drv.d1_hat)
    except (BringupError, LoopError) as exc:
        print(f'error: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print('error: interrupted; every process stopped', file=sys.stderr)
        return 130
    finally:
        if drv is not None:
            drv.close()
        if rclpy.ok():
            rclpy.try_shutdown()
    doc = finish(setup, rows, d1, wall, codes)
    c = doc['comparison']
    print(f"closed loop {doc['scenario']} ({doc['mode']}, {doc['transport']}, "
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
    return 0


if __name__ == '__main__':
    sys.exit(main())
