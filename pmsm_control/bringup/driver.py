"""closed_loop's own ROS node: setpoints out, motor_sim's true state and the
controller's ~/observed batches (d1_hat) in: no 1 kHz topic of another process."""
from __future__ import annotations

import threading
import time

import numpy as np


class Driver:
    """closed_loop's own ROS node: setpoints out, motor_sim's true state in."""

    def __init__(self, namespace: str = ''):
        """``namespace``: the axis it drives (``/axis0``); its topics are relative."""
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from std_msgs.msg import Float64, Float64MultiArray

        from pmsm_control.nodes.true_state import LOAD_TOPIC, RUN_UNTIL_TOPIC, TRUE_STATE_TOPIC
        from pmsm_control.bringup.spinner import NodeSpinner
        from pmsm_control.nodes.ros_msgs import SETPOINT_QOS

        self.node = rclpy.create_node('closed_loop', namespace=namespace or None)
        self.namespace = self.node.get_namespace()
        true_state, run_until = TRUE_STATE_TOPIC, RUN_UNTIL_TOPIC      # relative names
        ns = self.namespace.strip('/')
        self._bridge_diag = f'{ns}/drive_bridge:' if ns else 'drive_bridge:'
        deep = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100000,
                          reliability=ReliabilityPolicy.RELIABLE)
        self.pub = {name: self.node.create_publisher(Float64, topic, SETPOINT_QOS)
                    for name, topic in (('speed_ref', 'speed_ref'), ('load', LOAD_TOPIC),
                                        ('run_until', run_until))}
        self._Float64 = Float64
        self.rows: list[np.ndarray] = []
        self.observed: list[np.ndarray] = []
        self.max_k = -1
        self.last_progress = time.monotonic()
        self._lock = threading.Lock()
        self.node.create_subscription(Float64MultiArray, true_state, self._on_rows, deep)
        from pmsm_control.nodes.observed import OBSERVED_TOPIC
        self.node.create_subscription(Float64MultiArray, OBSERVED_TOPIC, self._on_observed, deep)
        # drive_bridge's own report of its lifecycle state and bus (its /diagnostics)
        self.bridge: dict[str, str] = {}
        # speed_controller's parameter services, for a scenario's live changes (made
        # here, before the executor spins in its thread)
        from rclpy.parameter_client import AsyncParameterClient
        self._params = AsyncParameterClient(self.node, 'speed_controller')
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 100)
        self._spinner = NodeSpinner(self.node)

    def _on_rows(self, msg) -> None:
        from pmsm_control.nodes.true_state import unpack_rows
        rows = unpack_rows(msg)
        with self._lock:
            self.rows.append(rows)
            if len(rows):
                self.max_k = max(self.max_k, int(rows[-1, 0]))
            self.last_progress = time.monotonic()

    def _on_observed(self, msg) -> None:
        from pmsm_control.nodes.observed import unpack_observed
        rows = unpack_observed(msg)
        with self._lock:
            self.observed.append(rows)

    def answered(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(seq, omega, d1_hat) of every sample the controller answered, in seq order (a
        sample answered twice, e.g. one the drive sent again, counts once: its last
        answer); experiments/loop_compare.py matches them to motor_sim's rows."""
        from pmsm_control.nodes.observed import OBSERVED_FIELDS
        with self._lock:
            rows = np.concatenate(self.observed) if self.observed else \
                np.zeros((0, len(OBSERVED_FIELDS)))
        col = {f: i for i, f in enumerate(OBSERVED_FIELDS)}
        rows = rows[np.argsort(rows[:, col['seq']], kind='stable')]
        seq = rows[:, col['seq']]
        rows = rows[np.r_[seq[1:] != seq[:-1], True]] if len(seq) else rows
        return rows[:, col['seq']], rows[:, col['omega']], rows[:, col['d1_hat']]

    def publish(self, name: str, value: float) -> None:
        m = self._Float64()
        m.data = float(value)
        self.pub[name].publish(m)

    def wait_acked(self, names, timeout: float = 10.0, check=lambda: None) -> bool:
        """Every subscriber has the last message on ``names``; ``check()`` (raises if a
        child died: a dead subscriber would hold the wait for the whole timeout) runs
        between slices of 0.1 s."""
        from rclpy.duration import Duration
        deadline = time.monotonic() + timeout
        pending = list(names)
        while pending:
            pending = [n for n in pending
                       if not self.pub[n].wait_for_all_acked(Duration(seconds=0.1))]
            check()
            if pending and time.monotonic() > deadline:
                return False
        return True

    def set_parameters(self, values: dict, timeout: float = 30.0, check=lambda: None) -> str:
        """Set ``values`` on the running speed_controller atomically (its set_parameters
        services, what `ros2 param set` uses); '' when it took them, else the reason.
        ``check()`` runs between waits (raises if a child died)."""
        from rclpy.parameter import Parameter

        deadline = time.monotonic() + timeout
        while not self._params.services_are_ready():
            check()
            if time.monotonic() > deadline:
                return f'its parameter services did not answer within {timeout:g} s'
            time.sleep(0.01)
        future = self._params.set_parameters_atomically(
            [Parameter(name, value=value) for name, value in values.items()])
        while not future.done():
            check()
            if time.monotonic() > deadline:
                return f'no reply within {timeout:g} s'
            time.sleep(0.001)
        result = future.result().result
        return '' if result.successful else (result.reason or 'refused')

    def _on_diag(self, msg) -> None:
        for st in msg.status:
            if st.name.startswith(self._bridge_diag):      # this axis's bridge
                self.bridge = {kv.key: kv.value for kv in st.values}

    def bridge_active(self) -> bool:
        """The bridge forwards commands and has its bus open (its /diagnostics says so)."""
        b = self.bridge
        return b.get('lifecycle') == 'active' and b.get('bus_open') == 'True'

    def all_rows(self) -> np.ndarray:
        with self._lock:
            return np.concatenate(self.rows) if self.rows else np.zeros((0, 11))

    def close(self) -> None:
        self._spinner.close()
