"""The soak's run: the real nodes on fault_bus, the plan's scenario and faults, what
happened on one clock, the true plant state, and the logs checked at the end.

Processes (each the installed executable, out/logs/<name>.<n>.log): fault_bus
(python-can-remote with faults), motor_sim (real time, apply_at next_period), and
either drive_bridge + speed_controller (layout ``separate``) or drive_stack with both
(layout ``stack``), and mcap_recorder. This process is the operator: it publishes
/speed_ref and /load_torque, calls the bridge's services, clears latched faults
(~/clear_faults, as an operator would) and asks every node for a parameter once a
second to see that it answers; floods and storms run as processes of their own
(soak/operator.py). The soak's clock is time.monotonic() from the scenario's start.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import secrets
import signal
import socket
import subprocess
import sys
import threading
import time
from multiprocessing.connection import Client
from pathlib import Path

import numpy as np
import yaml

from pmsm_control.bringup.processes import BringupError, Child, child_env, executable_dir, free_port
from pmsm_control.node_params import flatten, params_document
from pmsm_control.nodes.stacks import DUMP_SIGNAL
from pmsm_control.soak.fault_bus import KEY_ENV
from pmsm_control.soak.invariants import Events, Loss
from pmsm_control.soak.schedule import RESTARTS, Plan, Settings, value_at

#: what the recorder records: the operator's inputs, the controller's batches of its
#: answered samples and the true state, as a real-time loop is recorded
#: (docs/closed_loop.md): a subscriber in another process to a per-sample topic
#: costs the loop every write (docs/drive_stack.md)
RECORDED = ['/speed_ref', '/load_torque', '/speed_controller/observed', '/diagnostics',
            '/motor_sim/true_state']
BUS_FAULTS = ('corrupt', 'drop', 'duplicate', 'delay', 'reorder', 'babble', 'bus_off')
PROBE_PERIOD = 1.0         # s between liveness probes of one node
ANSWER_TIMEOUT = 5.0       # s: a node that has not answered a probe this long has stopped
START_GRACE = 30.0         # s a (re)started process gets to come up before it is probed
CALL_TIMEOUT = 2.0         # s: an operator service call not answered by then is asked again


@dataclasses.dataclass(frozen=True)
class Timing:
    """The drive's watchdogs for the soak's period (the product's settings, stated)."""

    Ts: float
    command_timeout: float       # drive_bridge: no command -> disable frames
    feedback_timeout: float      # drive_bridge: no feedback -> held disabled
    inverter_watchdog: float     # motor_sim: no valid command -> FAULT
    state_timeout: float         # speed_controller: no state -> zero, enable 0

    @classmethod
    def for_period(cls, Ts: float) -> 'Timing':
        # the 1 ms defaults are 10, 20, 20 and 20 periods; on a shared 2-core machine
        # the remote bus's latency reaches 10 ms, so 20, 30, 40 and 50 periods here,
        # never below the 1 ms defaults' absolute values
        return cls(Ts, max(20 * Ts, 0.01), max(30 * Ts, 0.02), max(40 * Ts, 0.02),
                   max(50 * Ts, 0.02))


def parse_overrides(items: list[str]) -> dict[str, dict]:
    """``NODE:NAME=VALUE`` (YAML value) -> {node: {name: value}}; ValueError with why."""
    out: dict[str, dict] = {}
    for item in items:
        node, sep, rest = item.partition(':')
        name, eq, value = rest.partition('=')
        if not sep or not eq or not node or not name:
            raise ValueError(f'{item!r} is not NODE:NAME=VALUE')
        if node not in ('motor_sim', 'drive_bridge', 'speed_controller', 'mcap_recorder'):
            raise ValueError(f'{item!r}: unknown node {node!r}')
        out.setdefault(node, {})[name] = yaml.safe_load(value)
    return out


class Operator:
    """The soak's own ROS node: setpoints out, true state and diagnostics in, services."""

    def __init__(self, Ts: float):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rcl_interfaces.srv import GetParameters
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from std_msgs.msg import Float64, Float64MultiArray
        from std_srvs.srv import Trigger

        from pmsm_control.bringup.spinner import NodeSpinner
        from pmsm_control.nodes.ros_msgs import SETPOINT_QOS
        from pmsm_control.nodes.true_state import LOAD_TOPIC, TRUE_STATE_TOPIC

        self.node = rclpy.create_node('soak')
        self.Ts = Ts
        self._Float64 = Float64
        self.pub = {'speed_ref': self.node.create_publisher(Float64, '/speed_ref', SETPOINT_QOS),
                    'load': self.node.create_publisher(Float64, LOAD_TOPIC, SETPOINT_QOS)}
        deep = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100000,
                          reliability=ReliabilityPolicy.RELIABLE)
        self.lock = threading.Lock()
        self.batches: list[tuple[float, np.ndarray]] = []      # (received, rows)
        self.node.create_subscription(Float64MultiArray, TRUE_STATE_TOPIC, self._on_rows, deep)
        self.state = 0                                        # the drive's, latest row
        self.omega = 0.0                                      # the rotor's, latest row [rad/s]
        self.bridge: dict[str, str] = {}
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 100)
        self.srv = {name: self.node.create_client(Trigger, f'/drive_bridge/{name}')
                    for name in ('enable', 'disable', 'clear_faults')}
        self.probe = {n: self.node.create_client(GetParameters, f'/{n}/get_parameters')
                      for n in ('speed_controller', 'drive_bridge', 'motor_sim', 'mcap_recorder')}
        self._Trigger, self._GetParameters = Trigger, GetParameters
        self._spinner = NodeSpinner(self.node)

    def _on_rows(self, msg) -> None:
        from pmsm_control.nodes.true_state import unpack_rows
        now = time.monotonic()
        rows = unpack_rows(msg)
        with self.lock:
            self.batches.append((now, rows))
            if len(rows):
                self.state = int(rows[-1, 9])
                self.omega = float(rows[-1, 2])

    def _on_diag(self, msg) -> None:
        for st in msg.status:
            if st.name.startswith('drive_bridge'):
                self.bridge = {kv.key: kv.value for kv in st.values}
                self.bridge['_t'] = time.monotonic()

    def publish(self, name: str, value: float) -> None:
        m = self._Float64()
        m.data = float(value)
        self.pub[name].publish(m)

    def call(self, name: str):
        """A bridge service, asynchronously: the future (None if no server)."""
        c = self.srv[name]
        if not c.service_is_ready():
            return None
        return c.call_async(self._Trigger.Request())

    def ask(self, node: str):
        c = self.probe[node]
        if not c.service_is_ready():
            return None
        return c.call_async(self._GetParameters.Request(names=['use_sim_time']))

    def rows(self) -> tuple[np.ndarray, float]:
        """All rows and the inverter clock's start on this clock: each row batch is
        published when its last period ends, so t0 <= received - (t_last + Ts); the
        least over all batches is the estimate (late only by the least latency)."""
        with self.lock:
            batches = list(self.batches)
        if not batches:
            return np.zeros((0, 11)), math.nan
        rows = np.concatenate([b for _, b in batches])
        return rows, min(r - (b[-1, 1] + self.Ts) for r, b in batches if len(b))

    def errors(self) -> dict[str, int]:
        """Exceptions its callbacks raised (NodeSpinner.errors)."""
        return dict(self._spinner.errors)

    def close(self) -> None:
        self._spinner.close()


class Soak:
    """One soak run (module docstring); ``run()`` returns the raw material of the report."""

    def __init__(self, settings: Settings, plan: Plan, layout: str, out: Path,
                 overrides: dict[str, dict], timing: Timing, chunk_interval: float = 0.25):
        self.s, self.plan, self.layout, self.out = settings, plan, layout, out
        self.overrides, self.timing, self.chunk_interval = overrides, timing, chunk_interval
        self.exe = executable_dir()
        self.key = secrets.token_hex(16)
        self.env = child_env({'ROS_LOG_DIR': str((out / 'logs' / 'ros').resolve()),
                              KEY_ENV: self.key})
        self.log_dir = out / 'logs'
        self.log_dir.mkdir(parents=True, exist_ok=True)
        (out / 'params').mkdir(exist_ok=True)
        (out / 'log').mkdir(exist_ok=True)
        self.children: dict[str, Child] = {}       # role -> the running process
        self.starts: dict[str, int] = {}           # role -> how many times started
        self.started_at: dict[str, float] = {}
        self.expected_exit: set[str] = set()
        self.stopped: set[str] = set()             # SIGSTOPped now
        self.ev = Events()
        self.notes: list[str] = []
        self._refusal: tuple | None = None         # (first t, message, last t) of ~/clear_faults
        self.segments: list[dict] = []             # recorder logs
        self.operator_results: list[dict] = []
        self.bus_stats: list[dict] = []
        self.t_run0 = math.nan
        self.t_end = math.inf

    # -- processes --------------------------------------------------------------------
    def _start(self, role: str, argv: list[str]) -> Child:
        n = self.starts.get(role, 0)
        self.starts[role] = n + 1
        child = Child(f'{role}.{n}', argv, self.log_dir, self.env)
        self.children[role] = child
        self.started_at[role] = time.monotonic()
        self.expected_exit.discard(role)
        return child

    def _node(self, role: str, name: str, doc: dict) -> Child:
        path = self.out / 'params' / f'{role}.yaml'
        path.write_text(yaml.safe_dump(doc, sort_keys=False))
        extra = []
        if name == 'drive_stack':
            extra = ['--nodes', 'speed_controller,drive_bridge']
        return self._start(role, [str(self.exe / name), *extra, '--ros-args', '--params-file',
                                  str(path)])

    def _start_bus(self) -> None:
        self._start('fault_bus', [sys.executable, '-m', 'pmsm_control.soak.fault_bus',
                                  '--port', str(self.port), '--control-port', str(self.cport),
                                  '--seed', str(self.s.seed + self.starts.get('fault_bus', 0))])
        deadline = time.monotonic() + 30.0
        while True:
            try:
                socket.create_connection(('127.0.0.1', self.port), 0.2).close()
                self.ctl = Client(('127.0.0.1', self.cport), authkey=self.key.encode())
                return
            except OSError:
                if not self.children['fault_bus'].alive() or time.monotonic() > deadline:
                    raise BringupError(f"fault_bus did not start "
                                       f"({self.children['fault_bus'].tail()})") from None
                time.sleep(0.05)

    def bus(self, *req) -> dict:
        try:
            self.ctl.send(req)
            return self.ctl.recv()
        except (OSError, EOFError) as exc:
            return {'ok': False, 'error': f'control port: {exc}'}

    def _design(self) -> dict:
        """speed_controller's parameters: ``design``'s gains for this period, with the
        one-step predictor (the drive applies each command from the next period)."""
        d = self.out / 'design'
        cmd = [str(self.exe / 'design'), '--motor', str(self.motor_file), '--period',
               repr(self.timing.Ts), '--delay', '1', '--no-certify', '--out', str(d)]
        r = subprocess.run(cmd, env=self.env, capture_output=True, text=True, timeout=300)
        if r.returncode != 0:
            raise BringupError(f'design failed: {r.stderr.strip()[-300:]}')
        doc = yaml.safe_load((d / 'speed_controller.yaml').read_text())
        return flatten(doc['speed_controller']['ros__parameters'])

    def _docs(self) -> dict[str, dict]:
        tm = self.timing
        bus = {'interface': 'remote', 'channel': self.url}
        sim = {**bus, 'mode': 'realtime', 'control_period': tm.Ts, 'apply_at': 'next_period',
               'watchdog_timeout': tm.inverter_watchdog, 'motor_file': str(self.motor_file),
               'load_torque': 0.0, 'true_state_batch': 10,
               # the bench's interlock: the dynamometer holds no torque while the drive
               # is not running (an active load would spin a coasting rotor past the
               # speed the drive can catch it at), exact to the PWM update
               'load_interlock': True,
               'stats_file': str((self.out / 'motor_sim_stats.json').resolve())}
        bridge = {**bus, 'command_timeout': tm.command_timeout,
                  'feedback_timeout': tm.feedback_timeout}
        # max_command_lag: the drive held off while its commands act more than 3
        # periods (6 ms at 2 ms) after their sample: a 12-period delay drove the loop
        # into an overcurrent trip, and so did about 5 (an 8.5 ms delay of the
        # command frames) with the limit at 5, in more than one run (docs/soak.md)
        ctrl = {**self.ctrl_params, 'control_period': tm.Ts, 'delay_compensation': True,
                'state_timeout': tm.state_timeout, 'max_command_lag': 3}
        for name, doc in (('motor_sim', sim), ('drive_bridge', bridge), ('speed_controller', ctrl)):
            doc.update(self.overrides.get(name, {}))
        self.ctrl_file = self.out / 'params' / 'speed_controller_nominal.yaml'
        self.ctrl_file.write_text(yaml.safe_dump(params_document('speed_controller', ctrl)))
        return {'motor_sim': params_document('motor_sim', sim),
                'drive_bridge': params_document('drive_bridge', bridge),
                'speed_controller': params_document('speed_controller', ctrl)}

    def start_drive(self, which: str) -> None:
        """(Re)start 'controller', 'bridge' (or, layout stack, both in drive_stack)."""
        docs = self.docs
        if self.layout == 'stack':
            self._node('stack', 'drive_stack', {**docs['drive_bridge'], **docs['speed_controller']})
        elif which == 'controller':
            self._node('controller', 'speed_controller', docs['speed_controller'])
        else:
            self._node('bridge', 'drive_bridge', docs['drive_bridge'])

    def start_recorder(self) -> None:
        n = len(self.segments)
        path = (self.out / 'log' / f'log_{n}').resolve()
        doc = params_document('mcap_recorder', {'output': str(path), 'topics': RECORDED,
                                         'chunk_interval': self.chunk_interval,
                                         **self.overrides.get('mcap_recorder', {})})
        self._node('recorder', 'mcap_recorder', doc)
        self.segments.append({'path': str(path), 'started_wall': time.time(),
                              'killed_wall': None, 'finished': False})

    def role_of(self, part: str) -> str:
        return 'stack' if self.layout == 'stack' else part

    # -- the run ----------------------------------------------------------------------
    def run(self) -> dict:
        from pmsm_control.config_files import package_config
        self.motor_file = package_config('motor.yaml').resolve()
        self.ctrl_params = self._design()
        self.port, self.cport = free_port(), free_port()
        self.url = f'ws://127.0.0.1:{self.port}/'
        import rclpy
        from rclpy.signals import SignalHandlerOptions
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        # every process of the run, this one too (read at rclpy.init()): a killed
        # node's participant dropped after 3 s, not 20 (the file says why); a
        # profile the user chose is left alone
        profile = os.environ.setdefault('FASTRTPS_DEFAULT_PROFILES_FILE', str(
            package_config('fastdds_fast_rediscovery.xml')))
        self.env['FASTRTPS_DEFAULT_PROFILES_FILE'] = profile
        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
        op = None
        try:
            self._start_bus()
            self.docs = self._docs()
            self._node('motor_sim', 'motor_sim', self.docs['motor_sim'])
            self.start_recorder()
            self.start_drive('bridge')
            if self.layout == 'separate':
                self.start_drive('controller')
            op = self.op = Operator(self.timing.Ts)
            self._wait_up()
            self._timeline()
        finally:
            self._shut_down()
            rows, t0 = (op.rows() if op else (np.zeros((0, 11)), math.nan))
            if op:
                op.close()
            rclpy.try_shutdown()
        return {'rows': rows, 't0': t0}

    def _exited(self):
        """Each process that exited unexpectedly since the last call, reported as a
        liveness violation once: (role, child, exit code)."""
        for role, c in list(self.children.items()):
            rc = c.popen.poll()
            if rc is not None and role not in self.expected_exit:
                self.expected_exit.add(role)
                self.ev.reported.append({'invariant': 'liveness', 't': self.now(),
                                         'process': c.name, 'what': f'exited with code {rc}',
                                         'log': c.tail(3)})
                yield role, c, rc

    def _alive_check(self) -> None:
        """Bring-up: an exited process ends the run."""
        for _, c, rc in self._exited():
            raise BringupError(f'{c.name} exited with code {rc} ({c.tail(3)})')

    def _wait_up(self, timeout: float = 120.0) -> None:
        op = self.op
        deadline = time.monotonic() + timeout
        n = op.node
        while True:
            self._alive_check()
            missing = []
            if not op.batches:
                missing.append('motor_sim /motor_sim/true_state')
            if not (op.bridge.get('lifecycle') == 'active' and op.bridge.get('bus_open') == 'True'):
                missing.append('drive_bridge active with its bus open')
            if op.pub['speed_ref'].get_subscription_count() < 2:
                missing.append('speed_controller and mcap_recorder on /speed_ref')
            if n.count_publishers('/drive/command') < 1:
                missing.append('speed_controller publishing /drive/command')
            subs = {s.node_name for t in RECORDED for s in n.get_subscriptions_info_by_topic(t)
                    if s.node_name == 'mcap_recorder'}
            if not subs:
                missing.append('mcap_recorder subscribed')
            if not missing:
                return
            if time.monotonic() > deadline:
                raise BringupError(f"nodes not up within {timeout:g} s: {'; '.join(missing)}")
            time.sleep(0.05)

    def now(self) -> float:
        return time.monotonic() - self.t_run0

    def _timeline(self) -> None:
        op, plan, s = self.op, self.plan, self.s
        self.t_run0 = time.monotonic()
        pending = sorted(((f.start, 'start', i) for i, f in enumerate(plan.faults)), key=lambda x: x[0])
        self.live: dict[int, dict] = {}           # fault index -> what is going on
        self.records = [dict(f.as_dict(), restarts=f.kind in RESTARTS) for f in plan.faults]
        sp_i = ld_i = dis_i = 0
        setpoint = load = None
        disable_state = None                       # (phase, t, future)
        last_pub = -1.0
        clear_fut = None
        last_clear_try = -10.0
        probes: dict[str, tuple] = {}
        flood_active = 0
        self._op_errors: set[str] = set()
        self._dumped_own = False
        while True:
            t = self.now()
            # the operator's own node: a callback that raised is a broken check
            for what, n in op.errors().items():
                if what not in self._op_errors:
                    self._op_errors.add(what)
                    self.ev.reported.append({'invariant': 'operator', 't': t, 'what':
                                             f'a callback of the soak\'s own node raised '
                                             f'{what} (traceback on stderr)'})
            if t >= s.duration and not self.live:
                op.publish('load', 0.0)          # the run is over: the bench lets go
                self.t_end = t
                break
            if t >= s.duration + 60.0:
                self.notes.append(f'faults still live 60 s after the end: {list(self.live)}')
                self.t_end = t
                break
            # scenario ----------------------------------------------------------------
            sp = value_at(plan.setpoints, t)
            # an overload brakes the rotor: against the rotation it found, and let go
            # once the rotor stalls (its speed through zero), as a dynamometer's stall
            # stop does: a load this large that drove the rotor would take it past
            # the speed the voltage circle holds (docs/soak.md "Limits")
            overload = []
            for i in self.live:
                st = self.live[i]
                if plan.faults[i].kind == 'overload' and not st.get('released'):
                    if op.omega * st['torque'] < 0.0:
                        st['released'] = self.records[i]['released'] = t
                    else:
                        overload.append(st['torque'])
            ld = overload[-1] if overload else value_at(plan.loads, t)
            flood_active = sum(1 for i in self.live if plan.faults[i].kind == 'setpoint_flood')
            if sp != setpoint:
                setpoint = sp
                self.ev.setpoints.append((t, sp))
                op.publish('speed_ref', sp)
            if ld != load:
                load = ld
                op.publish('load', ld)
            if t - last_pub >= 0.5 and not flood_active:
                # again and again: a restarted controller has no setpoint (volatile topic)
                op.publish('speed_ref', setpoint)
                op.publish('load', load)
                last_pub = t
            # operator disable / enable ------------------------------------------------
            if disable_state is None and dis_i < len(plan.disables) and t >= plan.disables[dis_i][0]:
                disable_state = ('disabling', t, op.call('disable'), t)
            elif disable_state and disable_state[0] == 'disabling':
                # A refused ~/disable may still hold the drive: with the bus down the
                # bridge keeps the hold for when it is back (docs/drive_bridge.md). So,
                # as an operator would, ask again every 0.5 s, and at the planned end
                # ask ~/enable whatever the answers were; only a done ~/disable opens
                # the window the checker holds the drive to.
                fut = disable_state[2]
                t_end = plan.disables[dis_i][1]
                if fut is not None and fut.done() and fut.result().success:
                    disable_state = ('held', t, None)
                elif t >= t_end:
                    why = 'no service' if fut is None else (
                        fut.result().message if fut.done() else 'no answer')
                    self.notes.append(f'~/disable at {disable_state[1]:.2f} s not done by '
                                      f'{t_end:.2f} s: {why}; ~/enable asked all the same')
                    disable_state = ('enabling', t, op.call('enable'), t)
                elif (fut is None or fut.done() or t - disable_state[3] > CALL_TIMEOUT) \
                        and t - disable_state[3] >= 0.5:
                    disable_state = ('disabling', disable_state[1], op.call('disable'), t)
            elif disable_state and disable_state[0] == 'held' and t >= plan.disables[dis_i][1]:
                fut = op.call('enable')
                self.ev.disables.append((disable_state[1], t))
                disable_state = ('enabling', t, fut, t)
            elif disable_state and disable_state[0] == 'enabling':
                # ~/enable until it is done (a latched fault is cleared meanwhile, below)
                fut = disable_state[2]
                if fut is not None and fut.done() and fut.result().success:
                    disable_state, dis_i = None, dis_i + 1
                elif t - disable_state[1] > 30.0:
                    self.notes.append(f'~/enable asked at {disable_state[1]:.2f} s never done')
                    disable_state, dis_i = None, dis_i + 1
                elif fut is None or fut.done() or t - disable_state[3] > CALL_TIMEOUT:
                    # (a call to a bridge killed meanwhile is never answered: ask again)
                    if t - disable_state[3] >= 0.5:
                        if fut is not None and fut.done() and len(disable_state) == 4:
                            self.notes.append(f'~/enable at {disable_state[1]:.2f} s refused: '
                                              f'{fut.result().message}; asked again every 0.5 s')
                        disable_state = ('enabling', disable_state[1], op.call('enable'), t, 1)
            # an operator clears a latched drive fault once nothing keeps causing it
            bus_live = any(plan.faults[i].kind in ('bus_restart', 'bus_off', 'kill_bridge')
                           for i in self.live)
            latched = op.bridge.get('fault_latched', 'none') not in ('none', '')
            if latched and not bus_live:
                if clear_fut is None and t - last_clear_try > 0.3:
                    clear_fut = (t, op.call('clear_faults'))
                    last_clear_try = t
            if clear_fut is not None:
                t_ask, fut = clear_fut
                if fut is None or t - t_ask > 5.0:
                    clear_fut = None
                elif fut.done():
                    res = fut.result()
                    if res.success:
                        self.ev.clears.append(t_ask)
                        op.bridge['fault_latched'] = 'none'    # until its next report
                    else:
                        self._clear_refused(t_ask, res.message)
                    clear_fut = None
            # faults ------------------------------------------------------------------
            while pending and pending[0][0] <= t:
                _, _, i = pending.pop(0)
                self._fault_start(i)
            for i in list(self.live):
                self._fault_step(i)
            # liveness ----------------------------------------------------------------
            self._probe(probes)
            self._alive_check_run()
            time.sleep(0.005)
        self._clear_refused(math.inf, '')          # the last spell of refusals, if any

    # -- faults ------------------------------------------------------------------------
    def _fault_start(self, i: int) -> None:
        f, rec, t = self.plan.faults[i], self.records[i], self.now()
        rec['t_start'] = t
        st = {'t': t}
        k = f.kind
        if k in BUS_FAULTS:
            ans = self.bus('set', k, f.params)
            if not ans.get('ok'):
                self.notes.append(f'{k} at {t:.2f} s not set: {ans.get("error")}')
            if k == 'bus_off' or (k == 'babble' and f.params['id'] < 0x110):
                st['loss'] = 'bridge'
        elif k == 'bus_restart':
            c = self.children['fault_bus']
            if not c.alive() or any(self.plan.faults[j].kind == k for j in self.live):
                self.notes.append(f'{k} at {t:.2f} s: the bus server is down already, skipped')
                rec['skipped'] = True
                self._fault_end(i, st, count=False)
                return
            self.expected_exit.add('fault_bus')
            c.popen.send_signal(getattr(signal, f.params['signal']))
            st['loss'] = 'bridge'
        elif k in ('kill_controller', 'kill_bridge'):
            part = k.split('_')[1]
            role = self.role_of(part)
            if role not in self.children or not self.children[role].alive() or \
                    role in self.stopped or any(self.plan.faults[j].kind in
                                                ('kill_controller', 'kill_bridge')
                                                and self.live[j].get('role') == role
                                                for j in self.live):
                self.notes.append(f'{k} at {t:.2f} s: {role} not running, skipped')
                rec['skipped'] = True
                self._fault_end(i, st, count=False)
                return
            self.expected_exit.add(role)
            self.children[role].popen.send_signal(signal.SIGKILL)
            st.update(loss='bridge' if self.layout == 'stack' else part, role=role)
        elif k == 'kill_recorder':
            c = self.children['recorder']
            if not c.alive() or any(self.plan.faults[j].kind == k for j in self.live):
                rec['skipped'] = True
                self._fault_end(i, st, count=False)
                return
            self.expected_exit.add('recorder')
            c.popen.send_signal(signal.SIGKILL)
            self.segments[-1]['killed_wall'] = time.time()
        elif k == 'stop_controller':
            role = self.role_of('controller')
            c = self.children.get(role)
            if c is None or not c.alive() or role in self.stopped:
                rec['skipped'] = True
                self._fault_end(i, st, count=False)
                return
            os.kill(c.popen.pid, signal.SIGSTOP)
            self.stopped.add(role)
            st.update(loss='bridge' if self.layout == 'stack' else 'controller', role=role)
        elif k in ('setpoint_flood', 'param_storm'):
            res = self.out / 'operator' / f'{k}_{i}.json'
            res.parent.mkdir(exist_ok=True)
            what = 'flood' if k == 'setpoint_flood' else 'storm'
            argv = [sys.executable, '-m', 'pmsm_control.soak.operator', what,
                    '--rate', str(f.params['rate']), '--duration', f'{f.end - f.start:.3f}',
                    '--seed', str(f.params['seed']), '--out', str(res)]
            if what == 'storm':
                argv += ['--params-file', str(self.ctrl_file)]
            st.update(child=self._start(f'{k}_{i}', argv), result=res)
            self.expected_exit.add(f'{k}_{i}')
        elif k == 'overload':
            # N m, against the rotation now (T_L > 0 brakes omega > 0)
            st['torque'] = math.copysign(f.params['torque'],
                                         self.op.omega or value_at(self.plan.setpoints, t))
        self.live[i] = st

    def _clear_refused(self, t: float, message: str) -> None:
        """Note a refused ~/clear_faults: the first of a spell of the same answer (the
        operator asks again every 0.3 s), with how long the spell has lasted so far."""
        last = self._refusal
        if last is not None and last[1] == message and t - last[2] < 1.0 and message:
            self._refusal = (last[0], message, t)
            return
        if last is not None:
            self.notes.append(f'~/clear_faults refused from {last[0]:.2f} s to '
                              f'{last[2]:.2f} s: {last[1]}')
        self._refusal = (t, message, t)

    def _fault_step(self, i: int) -> None:
        f, st, t = self.plan.faults[i], self.live[i], self.now()
        if f.kind in ('setpoint_flood', 'param_storm'):
            c = st['child']
            if c.alive():
                if t - st['t'] > (f.end - f.start) + 60.0:
                    c.popen.kill()
                return
            res = json.loads(st['result'].read_text()) if st['result'].exists() else \
                {'error': f'no result ({c.tail(3)})'}
            res['kind'] = f.kind
            self.operator_results.append(res)
            if 't_start' in res:                 # the flood's own window, on this clock
                self.records[i]['t_start'] = res['t_start'] - self.t_run0
                self.records[i]['t_end_attack'] = res['t_end'] - self.t_run0
            if res.get('invalid_accepted'):
                self.ev.reported.append({'invariant': 'parameters', 't': t,
                                         'what': 'invalid parameter sets accepted',
                                         'sets': res.get('invalid_accepted_sets')})
            if 'error' in res:
                self.notes.append(f'{f.kind} {i}: {res["error"]}')
            self.op.publish('speed_ref', value_at(self.plan.setpoints, t))
            self._fault_end(i, st)
            return
        if t < self.records[i]['start'] + (f.end - f.start):
            return
        k = f.kind
        if k in BUS_FAULTS:
            self.bus('clear', k)
        elif k == 'bus_restart':
            self.children['fault_bus'].popen.wait(10)
            self._start_bus()
            for j, other in self.live.items():       # faults in force go on
                if self.plan.faults[j].kind in BUS_FAULTS:
                    self.bus('set', self.plan.faults[j].kind, self.plan.faults[j].params)
        elif k in ('kill_controller', 'kill_bridge'):
            self.children[st['role']].popen.wait(10)
            self.start_drive(k.split('_')[1])
        elif k == 'kill_recorder':
            self.children['recorder'].popen.wait(10)
            self.start_recorder()
        elif k == 'stop_controller':
            os.kill(self.children[st['role']].popen.pid, signal.SIGCONT)
            self.stopped.discard(st['role'])
            self.started_at[st['role']] = time.monotonic()   # probes: time to catch up
        self._fault_end(i, st)

    def _fault_end(self, i: int, st: dict, count: bool = True) -> None:
        t = self.now()
        rec = self.records[i]
        rec['t_end'] = t
        if 'loss' in st:
            self.ev.losses.append(Loss(self.plan.faults[i].kind, st['loss'], st['t'], t))
        self.live.pop(i, None)

    # -- liveness ----------------------------------------------------------------------
    def _probe(self, probes: dict) -> None:
        """get_parameters to every node once a second; no answer in ANSWER_TIMEOUT s
        (while it is neither killed, stopped nor starting) is a liveness violation."""
        now = time.monotonic()
        roles = {'speed_controller': self.role_of('controller'),
                 'drive_bridge': self.role_of('bridge'), 'motor_sim': 'motor_sim',
                 'mcap_recorder': 'recorder'}
        for node, role in roles.items():
            c = self.children.get(role)
            if c is None or not c.alive() or role in self.stopped or \
                    now - self.started_at.get(role, now) < START_GRACE:
                probes.pop(node, None)
                continue
            if node not in probes:
                probes[node] = (now, self.op.ask(node))
                continue
            t_sent, fut = probes[node]
            if fut is not None and fut.done():
                if now - t_sent >= PROBE_PERIOD:
                    self.ev.checks['liveness'] = self.ev.checks.get('liveness', 0) + 1
                    probes.pop(node)
            elif now - t_sent > ANSWER_TIMEOUT:
                # where it is stuck: its threads' stacks into its log (nodes/stacks.py),
                # and the soak's own, once (its spinner may be the one that stopped)
                try:
                    os.kill(c.popen.pid, DUMP_SIGNAL)
                except OSError:
                    pass
                if not self._dumped_own:
                    import faulthandler
                    print('soak: a node did not answer; the soak\'s own threads:',
                          file=sys.stderr, flush=True)
                    faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
                    self._dumped_own = True
                self.ev.reported.append({'invariant': 'answering', 't': self.now(),
                                         'process': c.name, 'what': f'{node} did not answer '
                                         f'get_parameters within {ANSWER_TIMEOUT:g} s '
                                         f'(its stacks: {c.log_path.name})'})
                probes.pop(node)
                self.started_at[role] = now     # once per spell, not every tick
            elif fut is None:
                probes[node] = (t_sent, self.op.ask(node))

    def _alive_check_run(self) -> None:
        """During the run: the part is started again, as an operator would."""
        for role, _, _ in list(self._exited()):
            if role in ('controller', 'bridge', 'stack'):
                self.start_drive(role if role != 'stack' else 'bridge')
            elif role == 'recorder':
                self.start_recorder()
            elif role == 'fault_bus':
                self._start_bus()

    # -- the end -----------------------------------------------------------------------
    def _shut_down(self) -> None:
        """Controller, bridge (its disable frame), inverter (its figures), recorder
        (finishes the log), bus: each SIGINT, then SIGKILL after 15 s."""
        for role in list(self.stopped):
            c = self.children.get(role)
            if c and c.alive():
                os.kill(c.popen.pid, signal.SIGCONT)
        self.stopped.clear()
        for i, st in list(getattr(self, 'live', {}).items()):
            if 'child' in st and st['child'].alive():
                st['child'].popen.kill()
        order = ['controller', 'stack', 'bridge', 'motor_sim', 'recorder', 'fault_bus']
        codes = {}
        for role in order + [r for r in self.children if r not in order]:
            c = self.children.get(role)
            if c is None:
                continue
            was_alive = c.alive()
            self.expected_exit.add(role)
            codes[c.name] = c.stop(15.0)
            if role == 'recorder' and was_alive:
                self.segments[-1]['finished'] = codes[c.name] == 0
            if was_alive and codes[c.name] not in (0, None) and role != 'fault_bus' \
                    and not role.startswith(('setpoint_flood', 'param_storm')):
                self.ev.reported.append({'invariant': 'liveness', 't': self.now(),
                                         'process': c.name,
                                         'what': f'exit code {codes[c.name]} on SIGINT at the end',
                                         'log': c.tail(3)})
            if role == 'bridge' or role == 'stack':
                time.sleep(0.2)       # the disable frame reaches the inverter
        self.exit_codes = codes


def check_logs(segments: list[dict], chunk_interval: float) -> tuple[list[dict], list[dict]]:
    """Every finished log opens in rosbags; a killed recorder's log, after
    ``--recover``, opens too and ends at most chunk_interval before the kill."""
    from pmsm_control.logs.recover import recover
    results, violations = [], []
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        return [{'what': 'rosbags is not installed: the logs were not opened'}], []
    for seg in segments:
        path = Path(seg['path'])
        res = {'path': str(path), 'killed': seg['killed_wall'] is not None}
        if not path.exists():
            res['error'] = 'no log directory'
        else:
            try:
                if res['killed'] or not seg['finished']:
                    res['recover'] = recover(path)
                n, last = 0, None
                with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
                    for conn, ts, raw in r.messages():
                        n += 1
                        last = ts if last is None else max(last, ts)
                        if n == 1:
                            r.deserialize(raw, conn.msgtype)
                res['messages'] = n
                if res['killed']:
                    if last is not None:
                        res['lost_s'] = seg['killed_wall'] - last * 1e-9
                        if res['lost_s'] > chunk_interval:
                            violations.append({'invariant': 'log_loss', 't': math.nan,
                                               'log': str(path), 'what': 'killed recorder lost '
                                               f"{res['lost_s']:.3f} s > chunk_interval "
                                               f'{chunk_interval:g} s'})
                    elif seg['killed_wall'] - seg['started_wall'] > chunk_interval + 5.0:
                        violations.append({'invariant': 'logs', 't': math.nan, 'log': str(path),
                                           'what': 'killed recorder left no message'})
            except Exception as exc:  # noqa: BLE001 - any failure to open is the finding
                res['error'] = f'{type(exc).__name__}: {exc}'
        if 'error' in res:
            violations.append({'invariant': 'logs', 't': math.nan, 'log': str(path),
                               'what': f"does not open in rosbags: {res['error']}"})
        results.append(res)
    return results, violations
