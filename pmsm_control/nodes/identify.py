"""identify: measure a motor through its drive and write its motor file (docs/identify.md).

    identify --n-p 4 --i-max 6 --speed-max 100 [--params R_s,L_d,...] [--motor BASE.yaml]
             [--period 1e-3] [--out DIR] [--dry-run] [--then-design] [--ros-args ...]

A thin node over the core's ``Session`` (pmsm_control/identify/session.py): it talks to
the drive exactly as speed_controller does, /drive/state in, /drive/command out, through
drive_bridge, so it works against motor_sim and a real inverter alike. One sample in,
one voltage command out, in the subscription callback; a watchdog thread aborts on
stale state. Progress goes to stdout, one line per test. At the end (or at an abort)
every further sample is answered with zero voltage and enable = 0 until the node
exits, after which the bridge's command watchdog holds the drive disabled.

Outputs in ``--out`` (default out/identify-<time>/): motor.yaml (config/motor.yaml
format, each value's uncertainty and test in its comment), report.md, report.json,
fits.png (if matplotlib is installed); with ``--then-design`` also design/ from the
``design`` executable on the identified file. Bad input (a limit that cannot work, an
unknown parameter, no drive, a faulted drive): one line ``error: <what>: <reason>``,
exit 2, and the drive never enabled. An abort during the run: the same line, exit 1,
the drive disabled.
"""
from __future__ import annotations

import math
import signal
import sys
import threading
import time
from datetime import datetime
from pathlib import Path

from pmsm_control.config_errors import EXIT_BAD_INPUT, ArgumentParser, ConfigError
from pmsm_control.identify.session import IdentifyOptions, Session, parse_params, plan_text

DRIVE_TIMEOUT = 10.0


def parse_args(argv):
    p = ArgumentParser(prog='identify', description='Identify a PMSM through its drive '
                       '(/drive/state, /drive/command) and write its motor file.')
    p.add_argument('--n-p', type=int, help='pole pairs (given, not identified; default: '
                   "the base motor file's)")
    p.add_argument('--i-max', type=float, required=True,
                   help='current limit of every test [A]: references <= 0.8 of it, above it aborts')
    p.add_argument('--speed-max', type=float, required=True,
                   help='speed limit [rad/s]: speed points <= 0.9 of it, above it aborts')
    p.add_argument('--params', default='all',
                   help='parameters to identify: all or a comma-separated subset of '
                        'R_s,L_d,L_q,Phi,J,B (default all)')
    p.add_argument('--motor', type=Path, help='base motor file: limits, n_p and the values not '
                   'identified (config/motor.yaml format)')
    p.add_argument('--period', type=float, default=1e-3, help="the drive's sample period Ts [s]")
    p.add_argument('--bandwidth', type=float, default=0.0,
                   help='current-loop bandwidth [rad/s] (default 0.1/Ts)')
    p.add_argument('--state-timeout', type=float, default=0.25,
                   help='no drive state for this long [s] aborts the run (default 0.25)')
    p.add_argument('--drive-timeout', type=float, default=DRIVE_TIMEOUT,
                   help='wait this long [s] for the first drive state (default %(default)s)')
    p.add_argument('--out', type=Path, help='output directory (default out/identify-<time>)')
    p.add_argument('--dry-run', action='store_true', help='print the plan and exit')
    p.add_argument('--then-design', action='store_true',
                   help='run `design` on the identified motor file (into OUT/design)')
    return p.parse_args(argv)


def build_options(args):
    base = None
    if args.motor is not None:
        from pmsm_control.experiments.inputs import load_motor_strict
        base = load_motor_strict(args.motor)
    n_p = args.n_p if args.n_p is not None else (base[0].n_p if base else None)
    if n_p is None:
        raise ConfigError('--n-p', 'required (or a base motor file with n_p: --motor)')
    o = IdentifyOptions(n_p=n_p, i_max=args.i_max, speed_max=args.speed_max, Ts=args.period,
                        params=parse_params(args.params), bandwidth=args.bandwidth,
                        i_trip=base[1].i_trip if base else math.inf)
    o.validate()
    for key, v in (('--state-timeout', args.state_timeout), ('--drive-timeout', args.drive_timeout)):
        if not (math.isfinite(v) and v > 0.0):
            raise ConfigError(key, f'must be > 0 s, got {v!r}')
    return o, base


def progress_printer(test: str, i: int, n: int, text: str) -> None:
    print(f'[{i}/{n}] {test}: {text}', flush=True)


class IdentifyNode:
    """The ROS side: subscription, publisher, stale watchdog around one Session."""

    def __init__(self, session: Session, state_timeout: float):
        from rclpy.node import Node
        from std_msgs.msg import Float64MultiArray

        from pmsm_control.drive_interface import COMMAND_TOPIC, STATE_TOPIC
        from pmsm_control.nodes.ros_msgs import (LOOP_PUBLISHER_QOS, LOOP_QOS,
                                                 command_serializer)
        self.node = Node('identify')
        self.session = session
        self.state_timeout = state_timeout
        self.lock = threading.Lock()
        self.samples = 0
        self.bad_layout = 0
        self._cmd = command_serializer()
        self.pub = self.node.create_publisher(Float64MultiArray, COMMAND_TOPIC, LOOP_PUBLISHER_QOS)
        self.node.create_subscription(Float64MultiArray, STATE_TOPIC, self._on_state, LOOP_QOS)
        self._clock = self.node.get_clock()
        self._stop = threading.Event()
        self._watch = threading.Thread(target=self._watchdog, name='identify-stale', daemon=True)
        self._watch.start()

    def _publish(self, cmd) -> None:
        from pmsm_control.nodes.ros_msgs import command_values
        self.pub.publish(self._cmd(*command_values(cmd)))

    def _on_state(self, msg) -> None:
        from pmsm_control.nodes.ros_msgs import LayoutError, feedback_from_state, node_time
        try:
            fb = feedback_from_state(msg)
        except LayoutError:
            self.bad_layout += 1
            return
        with self.lock:
            self.samples += 1
            cmd = self.session.update(fb, node_time(self._clock))
            if cmd is not None:
                self._publish(cmd)

    def _watchdog(self) -> None:
        from pmsm_control.nodes.ros_msgs import node_time
        while not self._stop.wait(max(self.state_timeout / 4.0, 1e-3)):
            with self.lock:
                cmd = self.session.check_stale(self.state_timeout, node_time(self._clock))
                if cmd is not None:
                    self._publish(cmd)

    def destroy(self) -> None:
        self._stop.set()
        self._watch.join(1.0)
        self.node.destroy_node()


def run_on_drive(session: Session, args, ros_args) -> None:
    """Spin until the session is done (or no drive answers): the ROS part of main."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(True))
    rclpy.init(args=ros_args, signal_handler_options=SignalHandlerOptions.NO)
    node = IdentifyNode(session, args.state_timeout)
    executor = SingleThreadedExecutor()
    executor.add_node(node.node)
    try:
        t0 = time.monotonic()
        while rclpy.ok() and not session.done:
            executor.spin_once(timeout_sec=0.02)
            if stop:
                with node.lock:
                    session.abort(session.test or 'identify', 'interrupted (SIGINT/SIGTERM)')
                break
            if node.samples == 0 and time.monotonic() - t0 > args.drive_timeout:
                with node.lock:
                    session.abort('drive', f'no {"/drive/state"} within {args.drive_timeout:g} s '
                                  '(is drive_bridge running and the drive connected?)',
                                  bad_input=True)
                break
        # answer a little longer: every sample now gets zero voltage and enable = 0
        t1 = time.monotonic()
        while rclpy.ok() and node.samples and time.monotonic() - t1 < 0.3:
            executor.spin_once(timeout_sec=0.02)
    finally:
        executor.shutdown()
        node.destroy()
        rclpy.try_shutdown()


def write_results(session: Session, args, base, plan: str) -> Path:
    from pmsm_control.identify import outputs
    out = args.out or Path('out') / f'identify-{datetime.now():%Y%m%d-%H%M%S}'
    files = {}
    motor_line = 'Motor file: not written (the run did not finish).'
    if session.ok:
        built = outputs.identified_motor(session.result, session.o.n_p, base, session.o.i_max)
        if built is None:
            motor_line = ('Motor file: not written: some motor values were not identified '
                          '(--params) and no base motor file gives them (--motor).')
        else:
            motor, limits, src = built
            header = [f'Identified by `identify --n-p {session.o.n_p} --i-max {session.o.i_max:g} '
                      f'--speed-max {session.o.speed_max:g} --params {",".join(session.o.params)}`'
                      f' on {datetime.now():%Y-%m-%d %H:%M}', '(docs/identify.md). SI units, '
                      'phase values, the torque convention T_e = n_p Phi i_q.']
            files['motor.yaml'] = outputs.motor_yaml(motor, limits, src, header)
            motor_line = 'Motor file: motor.yaml.'
    out.mkdir(parents=True, exist_ok=True)
    png = out / '.fits.png'
    png_line = outputs.plot_fits(session, png) if session.result.estimates else 'Fits: none.'
    files['report.md'] = outputs.report_md(session, plan, png_line, motor_line)
    files['report.json'] = outputs.json_text(outputs.report_json(session))
    outputs.write_outputs(out, files, {'fits.png': png} if png.exists() else None)
    return out


def main(argv=None) -> int:
    from rclpy.utilities import remove_ros_args
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        args = parse_args(remove_ros_args(['identify'] + argv)[1:])
        options, base = build_options(args)
    except ConfigError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    plan = plan_text(options)
    print(plan, flush=True)
    if args.dry_run:
        return 0
    session = Session(options, on_progress=progress_printer)
    run_on_drive(session, args, ['identify'] + argv)
    r = session.result
    try:
        out = write_results(session, args, base, plan) if r.estimates or session.ok else None
    except ConfigError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    if r.error is not None:
        print(f'error: {r.error}', file=sys.stderr)
        if out is not None:
            print(f'partial report: {out}/report.md', file=sys.stderr)
        return EXIT_BAD_INPUT if r.bad_input else 1
    for name, e in r.estimates.items():
        print(f'{name:4s} = {e.value:.6g} {e.unit}  +- {e.sigma:.2g}  ({e.source})')
    print(f'drive time {r.facts.get("duration_s", 0.0):.2f} s; wrote {out}/', flush=True)
    if args.then_design:
        if not (out / 'motor.yaml').exists():
            print('error: --then-design: no motor file to design from (see report.md)',
                  file=sys.stderr)
            return EXIT_BAD_INPUT
        from pmsm_control.design.cli import main as design_main
        rc = design_main(['--motor', str(out / 'motor.yaml'), '--period', repr(options.Ts),
                          '--out', str(out / 'design')])
        if rc:
            return rc
    return 0


if __name__ == '__main__':
    sys.exit(main())
