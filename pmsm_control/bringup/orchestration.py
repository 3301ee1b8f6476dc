"""closed_loop's run: start the nodes, wait until they are up, drive the scenario
through them at the simulated time, stop them in the order that keeps the drive safe."""
from __future__ import annotations

import math
import time

import yaml

from pmsm_control.bringup.driver import Driver
from pmsm_control.bringup.processes import Bringup, BringupError
from pmsm_control.bringup.run_setup import NODES, REALTIME_SWITCH_INTERVAL, Setup


class LoopError(RuntimeError):
    """The run could not go on; the message says which part and why."""


def _unmet(drv: Driver, recorded: list[str] | None, intra: bool = False) -> list[str]:
    """Conditions of 'every node is up' that do not hold yet, in words; ``intra``: the
    controller and the bridge are connected inside drive_stack, not by subscriptions;
    ``recorded``: the recorder's topics, None without a recorder."""
    from pmsm_control.nodes.observed import OBSERVED_TOPIC
    record = recorded is not None

    def rec(topic: str) -> int:         # the recorder's subscription, where it takes topic
        return 1 if record and topic in recorded else 0
    n = drv.node
    loop = 0 if intra else 1
    subs = {name: pub.get_subscription_count() for name, pub in drv.pub.items()}
    need = [
        ('speed_controller subscribed to speed_ref', subs['speed_ref'] >= 1 + rec('speed_ref')),
        ('motor_sim subscribed to load_torque', subs['load'] >= 1 + rec('load_torque')),
        ('motor_sim subscribed to motor_sim/run_until', subs['run_until'] >= 1),
        ('motor_sim publishing motor_sim/true_state',
         n.count_publishers('motor_sim/true_state') >= 1),
        ('speed_controller publishing speed_controller/observed',
         n.count_publishers(OBSERVED_TOPIC) >= 1),
        ('drive_bridge publishing drive/state', n.count_publishers('drive/state') >= 1),
        ('speed_controller subscribed to drive/state',
         n.count_subscribers('drive/state') >= loop + rec('drive/state')),
        ('speed_controller publishing drive/command', n.count_publishers('drive/command') >= 1),
        ('drive_bridge subscribed to drive/command',
         n.count_subscribers('drive/command') >= loop + rec('drive/command')),
    ]
    if record:
        for topic in recorded:
            subs = n.get_subscriptions_info_by_topic(topic)
            need.append((f'mcap_recorder subscribed to {topic}',
                         any(s.node_name == 'mcap_recorder' for s in subs)))
    missing = [what for what, ok in need if not ok]
    if not missing and not drv.bridge_active():
        missing.append('drive_bridge lifecycle state active')
    return missing


def _wait(cond, timeout: float, what, b: Bringup, drv: Driver | None = None,
          stall: float | None = None) -> None:
    """Poll ``cond`` (children alive); LoopError with ``what()`` on timeout or stall."""
    deadline = time.monotonic() + timeout
    while not cond():
        b.check_alive()
        now = time.monotonic()
        if now > deadline or (stall and drv and now - drv.last_progress > stall):
            raise LoopError(what())
        time.sleep(0.005)


def run_loop(setup: Setup, b: Bringup, drv: Driver, startup_timeout: float,
             stall_timeout: float, on_start=None) -> float:
    """Drive the scenario through the running nodes; returns the wall time of the run.
    ``b``: the Bringup, or one axis's view of it; ``on_start()``: called once the nodes
    are up.

    First the pre-roll (setup.k0 = loop_compare.PREROLL + delay samples at rest, speed_ref 0, no load:
    the drive gets enabled), then the scenario from motor_sim's sample k0.
    """
    from pmsm_control.experiments.loop_compare import Segment, segments

    state = {'missing': []}

    def up():
        state['missing'] = _unmet(drv, setup.recorded() if setup.record else None,
                                  setup.transport == 'inproc')
        return not state['missing']
    _wait(up, startup_timeout, lambda: f'nodes did not come up within {startup_timeout:g} s '
          f"(still waiting for: {'; '.join(state['missing'])})", b)
    if on_start is not None:
        on_start()
    Ts, n, k0 = setup.Ts, setup.scenario.steps, setup.k0
    lock = setup.mode == 'lockstep'
    # motor_sim sample numbers: the pre-roll, then the scenario shifted by k0
    changes = dict(setup.changes)    # scenario sample -> parameters set before it
    plan = [Segment(0, k0, 0.0, 0.0)] + [Segment(g.k_start + k0, g.k_end + k0, g.speed_ref,
                                                 g.load_torque)
                                         for g in segments(setup.scenario, changes)]

    def reached(k_end):
        _wait(lambda: drv.max_k >= k_end - 1, math.inf,
              lambda: f'no progress for {stall_timeout:g} s at sample {drv.max_k + 1} '
                      f'(logs in {b.log_dir})', b, drv, stall_timeout)
    drv.last_progress = t_run = time.monotonic()
    prev = (None, None)
    for i, seg in enumerate(plan):
        changed = [name for name, old, new in (('speed_ref', prev[0], seg.speed_ref),
                                                 ('load', prev[1], seg.load_torque)) if old != new]
        if not lock and i > 1:           # real time: the wall clock places the changes
            delay = t_run + (seg.k_start - k0) * Ts - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        for name in changed:
            drv.publish(name, seg.speed_ref if name == 'speed_ref' else seg.load_torque)
        change = changes.get(seg.k_start - k0) if i > 0 else None
        if change:
            # A live change, as `ros2 param set`: the node's reply comes after its
            # callback has queued the new law, which the next sample takes over. In
            # lockstep motor_sim holds before this segment: that sample is k_start.
            reason = drv.set_parameters(change, check=b.check_alive)
            if reason:
                raise LoopError(f'speed_controller refused the change {change} at sample '
                                f'{seg.k_start - k0}: {reason}')
        if lock or i <= 1:
            # Acknowledged by every subscriber before the sample that must see it.
            if not drv.wait_acked(changed, check=b.check_alive):
                raise LoopError('setpoint not acknowledged by its subscribers within 10 s')
            end = seg.k_end if (lock or i == 0) else n + k0
            drv.publish('run_until', (end - 0.5) * Ts)
            if i == 1:
                t_run = time.monotonic()
        if lock or i == 0:
            reached(seg.k_end)
        prev = (seg.speed_ref, seg.load_torque)
    reached(n + k0)
    return time.monotonic() - t_run


def shut_down(b: Bringup, server: bool = True) -> dict[str, int | None]:
    """Controller first, then the bridge (its SIGINT sends the disable frame), then the
    inverter (it writes its figures), the recorder (finishes the MCAP), the server
    (``server``; several axes: after the last axis).
    drive_stack keeps that order inside its one process (nodes/drive_stack.py)."""
    codes = {}
    if b.get('drive_stack') is not None:
        codes['drive_stack'] = b.stop('drive_stack')
    else:
        for name in ('speed_controller', 'drive_bridge'):
            codes[name] = b.stop(name)
        time.sleep(0.2)                  # the disable frame reaches the held inverter
        codes['motor_sim'] = b.stop('motor_sim')
    for name in ('mcap_recorder', 'can_server') if server else ('mcap_recorder',):
        if b.get(name) is not None:
            codes[name] = b.stop(name)
    return codes


def start_nodes(setup: Setup, b: Bringup) -> None:
    """The node processes with their parameter files in out/params/ (and the server)."""
    params_dir = setup.out / 'params'
    params_dir.mkdir(exist_ok=True)
    setup.record = setup.record and (b.exe_dir / 'mcap_recorder').exists()
    inproc = setup.transport == 'inproc'
    docs = setup.params(b.start_can_server() if setup.shared_bus else None)
    ns = ['-r', f'__ns:={setup.namespace}'] if setup.namespace else []
    if not setup.record:
        docs.pop('mcap_recorder', None)

    def write(name, doc):
        path = params_dir / f'{name}.yaml'
        path.write_text(yaml.safe_dump(doc, sort_keys=False))
        return str(path)
    if inproc:
        stack = {}
        for name in NODES:
            stack.update(docs.pop(name))
        opts = ['--loop', setup.loop_path]
        if setup.cpu is not None:
            opts += ['--cpu', str(setup.cpu)]
        if setup.mode == 'realtime':
            opts += ['--switch-interval', str(REALTIME_SWITCH_INTERVAL)]
            if setup.thread_priority:
                opts += ['--thread-priority', str(setup.thread_priority)]
        b.start('drive_stack', '--nodes', ','.join(NODES), *opts, '--ros-args', *ns,
                '--params-file', write('drive_stack', stack))
    else:
        # One process per node: the processes of launch/sim.launch.yaml, with this run's
        # parameter file and bus as its arguments (the file is exercised, not parsed only).
        from pmsm_control.bringup.launch_file import LaunchFileError, expand, launch_path
        combined = {}
        for name in (*NODES, 'mcap_recorder'):
            combined.update(docs.pop(name, {}))
        try:
            sim = expand(launch_path('sim.launch.yaml'), {
                'interface': 'remote', 'channel': b.can_url, 'node_id': str(setup.node_id),
                'namespace': setup.namespace, 'params_file': write('sim', combined),
                'record_dir': str((setup.out / 'log').resolve())})
        except LaunchFileError as exc:
            raise BringupError(str(exc)) from None
        for proc in sim.processes:
            if proc.exec != 'mcap_recorder' or setup.record:
                b.start(proc.exec, *proc.ros_args())
    for name, doc in docs.items():
        b.start(name, '--ros-args', *ns, '--params-file', write(name, doc))
