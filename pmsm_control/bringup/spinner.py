"""One node spun by its own executor in a background thread, until ``close()``.

The bring-up's scenario driver (bringup/driver.py) and the soak's operator
(soak/runner.py) each talk to the nodes from the caller's thread while their
subscriptions and service answers arrive in this one.
"""
from __future__ import annotations

import threading


class NodeSpinner:
    """Spin ``node`` (a created rclpy Node) in a daemon thread."""

    def __init__(self, node):
        from rclpy.executors import SingleThreadedExecutor

        self.node = node
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(node)
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        try:
            while not self._stop.is_set():
                self.executor.spin_once(timeout_sec=0.05)
        except Exception:  # noqa: BLE001 - context shut down at the end
            pass

    def close(self) -> None:
        """Stop spinning first: a thread left inside rclpy at exit aborts the process."""
        self._stop.set()
        self.thread.join(5.0)
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
