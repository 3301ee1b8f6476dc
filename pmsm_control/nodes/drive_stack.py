"""drive_stack: speed_controller and drive_bridge (and motor_sim) composed in one process.

    ros2 run pmsm_control drive_stack --ros-args --params-file my_drive.yaml
    drive_stack [--nodes speed_controller,drive_bridge[,motor_sim]] [--no-intra-process]
                [--loop direct|messages] [--cpu N] [--switch-interval S] [--ros-args ...]

The same node classes as the separate executables, composed the way a ROS 2
component container composes them: one process, one executor for the ROS
callbacks, each node under its own name with its own parameters (a parameter file
with sections ``speed_controller:``, ``drive_bridge:``, ``motor_sim:`` configures
all of them; ``ros2 param set /speed_controller ...`` works as before).

Intra-process (default, when both speed_controller and drive_bridge are in the
stack): rclpy has no counterpart of rclcpp's ``use_intra_process_comms``, so the
container wires it. The bridge's CAN reader thread hands each drive sample to the
controller's loop core (control/speed_loop.py) as a typed DriveFeedback, and the
DriveCommand it returns goes straight back to the bridge and out on the bus: one
sample costs no message, no executor wake-up and no middleware hop. /drive/state,
/drive/command and the operator topics are still published, for recorders and
tools, after the command is on the bus; but the two loop subscriptions are not
created, so another node's /drive/command does not reach this drive
(``--no-intra-process`` keeps them, and the topics carry the loop as between
separate processes). ``--loop messages`` keeps the intra-process call but passes
/drive/state and /drive/command messages along it, as a baseline for
benchmarks/bench_closed_loop.py.

With motor_sim in the stack (simulation), give motor_sim and drive_bridge
``interface: virtual`` and the same ``channel``: python-can's in-process bus.
The nodes on ``use_sim_time`` share one clock source (nodes/stack_clock.py): motor_sim's
clock thread where it publishes /clock (no /clock subscription, no executor wake per
tick), else one /clock subscription for all of them.

``--cpu N`` runs the whole process on CPU N (pmsm_control/realtime.py): the sample
is handed from thread to thread under the GIL, and across cores every hand-over
is a cross-core wake-up (benchmarks/bench_closed_loop.py prints lockstep pinned and
unpinned in one run). Pick a CPU nothing else busy runs on (``isolcpus`` on a
robot). With the nodes' ``realtime_priority`` parameters the CAN reader (which runs
the controller) and motor_sim's clock get SCHED_FIFO. ``--switch-interval S``
shortens how long a thread woken for its deadline waits for the GIL before the
holder must yield it. After start-up the garbage collector's
permanent generation takes everything built so far (gc.freeze), so its full
passes scan only what the loop allocates.

SIGINT/SIGTERM stop it in the order that keeps the drive safe: the controller's
last command (zero voltage, enable=0), the bridge's disable frame, motor_sim (once
it has taken the disable) stops its clock and writes its figures, then the bridge's
lifecycle shutdown (disable frame again, bus closed); before it, up to 5 s for the
observers (the recorder) to acknowledge everything published. Bad parameters: one
line and exit 2. See docs/drive_stack.md.
"""
from __future__ import annotations

import argparse
import gc
import math
import signal
import sys
import threading
import time

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args

from pmsm_control.config_errors import EXIT_BAD_INPUT, ArgumentParser, ConfigError
from pmsm_control.nodes.ros_msgs import drain
from pmsm_control.realtime import floor_python_threads, pin_process

NODE_NAMES = ('speed_controller', 'drive_bridge', 'motor_sim')
DEFAULT_NODES = ('speed_controller', 'drive_bridge')
LOOP_PATHS = ('direct', 'messages')


def parse_args(argv: list[str]) -> argparse.Namespace:
    p = ArgumentParser(prog='drive_stack', description=__doc__.split('\n')[0])
    p.add_argument('--nodes', default=','.join(DEFAULT_NODES),
                   help='comma-separated nodes to compose (default: %(default)s; '
                        f'any of {", ".join(NODE_NAMES)})')
    p.add_argument('--no-intra-process', action='store_true',
                   help='connect speed_controller and drive_bridge through the topics')
    p.add_argument('--loop', choices=LOOP_PATHS, default='direct',
                   help='intra-process: the controller called with typed samples (direct) '
                        'or with loop messages (the benchmark baseline) (default: %(default)s)')
    p.add_argument('--cpu', type=int, help='run the whole process on this CPU (default: '
                   "wherever the OS schedules it)")
    p.add_argument('--thread-priority', type=int, default=0, metavar='P',
                   help='SCHED_FIFO P (1..99) for every Python thread that has no priority of '
                        'its own (executor, watchdogs), so that a GIL holder is not preempted '
                        "by the machine's other processes while a loop thread waits for it; "
                        'below the nodes\' realtime_priority (default 0: off)')
    p.add_argument('--switch-interval', type=float, metavar='S',
                   help="CPython's GIL switch interval [s] (default: Python's 0.005); "
                        'smaller: a thread woken for a deadline waits less for the GIL')
    args = p.parse_args(argv)
    if args.switch_interval is not None and not (math.isfinite(args.switch_interval) and
                                                  1e-6 <= args.switch_interval <= 0.1):
        p.error(f'--switch-interval: must be in 1e-6..0.1 s, got {args.switch_interval:g}')
    if not 0 <= args.thread_priority <= 99:
        p.error(f'--thread-priority: must be 0..99, got {args.thread_priority}')
    names = [n.strip() for n in args.nodes.split(',') if n.strip()]
    bad = [n for n in names if n not in NODE_NAMES]
    if bad or not names or len(set(names)) != len(names):
        p.error(f'--nodes: expected distinct names from {", ".join(NODE_NAMES)}, '
                f'got {args.nodes!r}')
    args.names = names
    return args


class DriveStack:
    """The composed nodes and their executor (module docstring)."""

    def __init__(self, names: list[str], intra_process: bool = True, loop: str = 'direct'):
        # Imported here: each pulls in its own dependencies (numba kernels, python-can).
        from pmsm_control.nodes.drive_bridge import DriveBridge
        from pmsm_control.nodes.motor_sim import MotorSim
        from pmsm_control.nodes.speed_controller import SpeedController
        self.motor_sim = MotorSim() if 'motor_sim' in names else None
        self.bridge = DriveBridge() if 'drive_bridge' in names else None
        self.controller = SpeedController() if 'speed_controller' in names else None
        self.nodes = [n for n in (self.motor_sim, self.bridge, self.controller) if n is not None]
        self.intra_process = intra_process and self.bridge is not None and \
            self.controller is not None
        if self.intra_process and loop == 'direct':
            self.bridge.connect_direct(self.controller.connect_direct(self.bridge.write_command))
        elif self.intra_process:
            state_input = self.controller.connect_intra_process(self.bridge.take_command)
            self.bridge.connect_intra_process(state_input)
        # The nodes on simulated time share one source: motor_sim's clock, else one
        # /clock subscription (nodes/stack_clock.py).
        from pmsm_control.nodes.stack_clock import StackClock
        self.clock = StackClock(self.nodes, self.motor_sim)
        # One SingleThreadedExecutor: rclpy 7.1.6's EventsExecutor stalls when other
        # threads publish, and here the CAN reader thread publishes (docs/drive_bridge.md).
        self.executor = SingleThreadedExecutor()
        for node in self.nodes:
            self.executor.add_node(node)

    def start(self) -> str | None:
        """Bring the bridge up (autostart parameter) and start the inverter clock."""
        if self.bridge is not None and self.bridge.get_parameter('autostart').value:
            error = self.bridge.autostart()
            if error is not None:
                return error
        if self.motor_sim is not None:
            self.motor_sim.start()
        return None

    def failed(self) -> str | None:
        ms = self.motor_sim
        if ms is not None and ms.stop.is_set():
            return f'motor_sim stopped: {ms.failure or "its clock ended"}'
        return None

    def spin(self, stop: threading.Event) -> None:
        while not stop.is_set() and rclpy.ok() and self.failed() is None:
            self.executor.spin_once(timeout_sec=0.05)

    def finish(self, disable_wait: float = 1.0) -> None:
        """Shut down in the order of the module docstring; every step runs.

        motor_sim stops as soon as it has taken the disable frame, before the bridge's
        lifecycle shutdown (which takes a few hundred ms: its threads are joined): a
        lockstep inverter left waiting that long for an answer would count a period
        without one."""
        steps = []
        if self.controller is not None:
            steps.append(lambda: self.controller.disable_drive('node stopping'))
        if self.bridge is not None:
            steps.append(self.bridge.emergency_disable)
        if self.motor_sim is not None:
            ms = self.motor_sim
            if self.bridge is not None:
                # The disable frame is on the in-process bus: let the inverter take it.
                steps.append(lambda: _wait_for(lambda: ms.disabled or not ms.thread.is_alive(),
                                               disable_wait))
            steps.append(ms.finish)
        # Everything published has reached the recorder and the other observers
        # before the publishers go away (ros_msgs.drain).
        steps.append(lambda: drain(self.nodes))
        if self.bridge is not None:
            steps.append(self.bridge.finish)
        errors = []
        for step in steps:
            try:
                step()
            except Exception as exc:  # noqa: BLE001 - the next steps must still run
                errors.append(f'{type(exc).__name__}: {exc}')
        self.executor.shutdown()
        for node in self.nodes:
            node.destroy_node()
        if errors:
            print(f'error: while stopping: {"; ".join(errors)}', file=sys.stderr)


def _wait_for(cond, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while not cond() and time.monotonic() < deadline:
        time.sleep(0.002)


def main(argv=None) -> int:
    argv = sys.argv if argv is None else argv
    args = parse_args(remove_ros_args(argv)[1:])
    from pmsm_control.nodes.stacks import dump_stacks_on_signal
    dump_stacks_on_signal()            # kill -USR1: every thread's stack to stderr
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    # Own signal handling (as each node's main): the disable frames must go out
    # before rclpy shuts the context down.
    if args.cpu is not None:      # before any thread exists: every later one inherits it
        error = pin_process(args.cpu)
        if error is not None:
            print(f'error: --cpu: {error}', file=sys.stderr)
            return EXIT_BAD_INPUT
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    from pmsm_control.drive_can.bus import BusOpenError
    try:
        stack = DriveStack(args.names, intra_process=not args.no_intra_process, loop=args.loop)
    except (ConfigError, ParameterException, BusOpenError, ValueError) as exc:
        print(f'error: {exc}', file=sys.stderr)
        rclpy.try_shutdown()
        return EXIT_BAD_INPUT
    code = 0
    # Everything built so far (modules, nodes, numba kernels) is permanent: keep the
    # garbage collector's full passes, which stop every thread, to what the loop makes.
    gc.collect()
    gc.freeze()
    if args.switch_interval is not None:
        sys.setswitchinterval(args.switch_interval)
    error = stack.start()
    if error is not None:
        print(f'error: {error}', file=sys.stderr)
        code = EXIT_BAD_INPUT
        stop.set()
    # after start: the bridge's threads exist (autostart), and the main thread runs the
    # executor from here on
    _, refused = floor_python_threads(args.thread_priority)
    if refused:
        print(f'warning: --thread-priority: {refused}; running with normal scheduling',
              file=sys.stderr)
    try:
        stack.spin(stop)
        failure = stack.failed()
        if failure is not None and not stop.is_set():
            print(f'error: {failure}', file=sys.stderr)
            code = 1
    finally:
        stack.finish()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
