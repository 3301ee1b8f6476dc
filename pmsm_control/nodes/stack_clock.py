"""One source of simulated time for the nodes composed in one drive_stack process.

Each rclpy node with ``use_sim_time`` has its own TimeSource, and each TimeSource its
own /clock subscription: in a lockstep run (1 kHz /clock) every tick woke the stack's
executor, which rebuilds its wait set over every entity of every node in Python,
under the GIL the loop thread needs. That cost the loop three quarters of its
throughput (docs/closed_loop.md, "Simulated time in lockstep"); one subscription
shared by all nodes (each tick still one executor wake) cost the same.

So the stack's nodes share one source, as a component container shares one clock:

- motor_sim in the stack, publishing /clock: it sets the time on the other nodes'
  clocks itself, from its clock thread, at t_k before sample k goes out (where it
  publishes /clock, which the recorder and the other processes still get). No /clock
  subscription in the process, no executor wake per tick, and sample k is stamped
  k Ts by construction (through the subscription it was the last tick the executor
  happened to have taken).
- otherwise (/clock from another process: a simulator, ``replay``): one /clock
  subscription, on the first such node, sets the time on all of their clocks
  (rclpy's ``TimeSource.attach_clock``).

Only the nodes whose ``use_sim_time`` is true at start-up join; their own /clock
subscriptions are removed. A node's ``use_sim_time`` changed later is still taken by
its own TimeSource (false: the system clock; true again: a subscription of its own);
with the shared subscription, a change on the first node switches all of them.
"""
from __future__ import annotations

from rclpy.clock_type import ClockType
from rclpy.time import Time
from rclpy.time_source import CLOCK_TOPIC, TimeSource


class StackClock:
    """The shared simulated time of ``nodes``; ``motor_sim``: the in-process source,
    if it publishes /clock (``source`` then is ``'motor_sim'``, else ``'/clock'``,
    or None when no node is on simulated time)."""

    def __init__(self, nodes, motor_sim=None):
        self.nodes = [n for n in nodes if n.get_parameter('use_sim_time').value]
        self.clocks = [n.get_clock() for n in self.nodes]
        self.source = None
        self._time_source = None
        if not self.nodes:
            return
        for node in self.nodes:
            for sub in [s for s in node.subscriptions if s.topic_name == CLOCK_TOPIC]:
                node.destroy_subscription(sub)
        if motor_sim is not None and motor_sim.publishes_clock:
            motor_sim.clock_listeners.append(self.set_ns)
            self.source = 'motor_sim'
        else:
            # one subscription (on the first node) for every clock of the stack
            self._time_source = TimeSource(node=self.nodes[0])
            for clock in self.clocks:
                self._time_source.attach_clock(clock)
            self.source = CLOCK_TOPIC

    def set_ns(self, ns: int) -> None:
        """Every clock of the stack at simulated time ``ns`` [ns] (motor_sim's thread)."""
        t = Time(nanoseconds=ns, clock_type=ClockType.ROS_TIME)
        for clock in self.clocks:
            clock.set_ros_time_override(t)
