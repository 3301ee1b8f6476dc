"""One node spun by its own executor in a background thread, until ``close()``.

The bring-up's scenario driver (bringup/driver.py) and the soak's operator
(soak/runner.py) each talk to the nodes from the caller's thread while their
subscriptions and service answers arrive in this one.

A callback that raises must not end the thread: every later message and service
answer of the node would then go unseen while the caller goes on as if nothing had
happened. The exception is written to stderr (its first occurrence of each kind with
its traceback), counted in ``errors``, and the spinning goes on.
"""
from __future__ import annotations

import sys
import threading
import traceback


class NodeSpinner:
    """Spin ``node`` (a created rclpy Node) in a daemon thread."""

    def __init__(self, node):
        from rclpy.executors import SingleThreadedExecutor

        self.node = node
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(node)
        self.errors: dict[str, int] = {}      # 'Type: message' -> times raised
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        import rclpy
        while not self._stop.is_set():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception as exc:  # noqa: BLE001 - a callback's error, or shutdown
                if self._stop.is_set() or not rclpy.ok(context=self.node.context):
                    return                          # the context shut down at the end
                key = f'{type(exc).__name__}: {exc}'
                self.errors[key] = self.errors.get(key, 0) + 1
                if self.errors[key] == 1:
                    print(f'error: in a callback of node {self.node.get_name()} (spinning '
                          f'goes on):\n{traceback.format_exc()}', file=sys.stderr, flush=True)

    def close(self) -> None:
        """Stop spinning first: a thread left inside rclpy at exit aborts the process."""
        self._stop.set()
        self.thread.join(5.0)
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
