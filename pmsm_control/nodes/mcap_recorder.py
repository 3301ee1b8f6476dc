"""mcap_recorder: record topics into a rosbag2-layout MCAP bag (docs/mcap.md).

Wiring: for each topic in ``topics`` the node waits for a publisher to appear in the
graph, takes its type and RIHS01 type hash from ``get_publishers_info_by_topic``,
subscribes *raw* (serialized CDR bytes, no deserialization cost) with a QoS that
matches every publisher (reliable if all offer reliable, as rosbag2 adapts it) and a
deep keep-last queue. A callback only appends (receive time, bytes) to a deque; the
main loop alternates ``spin_once`` with writing what is queued (logs/writer.py), so
one thread does everything: a separate writer thread was tried and starved the
executor (each callback has to re-take the GIL from a busy writer, up to the 5 ms
switch interval each time: 1-2 s stalls and lost messages at 9 topics x 1 kHz).
A chunk is closed at least every ``chunk_interval`` - WRITE_GAP s, so that a SIGKILL
loses at most the last ``chunk_interval`` s (the open chunk and what waits for its
write), given the process gets the CPU; files are split by size/duration. SIGINT, SIGTERM and node shutdown take
what DDS already delivered, then finish the file (summary, indexes, metadata.yaml).

``mcap_recorder --recover PATH`` (no ROS needed) turns the unfinished files of a
killed recording into finished ones (logs/recover.py).
"""
from __future__ import annotations

import collections
import datetime
import importlib
import signal
import sys
import threading
import time

from pmsm_control.config_errors import EXIT_BAD_INPUT, ConfigError, check_number

# Relative names resolve in the recorder's namespace (in /axis0: /axis0/speed, ...);
# /diagnostics is absolute by convention.
DEFAULT_TOPICS = ['speed', 'd1_hat', 'iq', 'speed_ref', 'id', 'drive/state',
                  'drive/command', '/diagnostics', 'load_torque']
DRAIN_S = 0.5   # s, longest time spent taking already-delivered messages at shutdown
#: s, the longest a received message waits for the main loop's next write (its
#: spin_once timeout): a chunk closed ``chunk_interval`` after the last one would hold
#: only what came in up to WRITE_GAP before, so chunks close that much earlier
WRITE_GAP = 0.05


def _message_class(type_name: str):
    """The rosidl Python class of ``pkg/msg/Type``."""
    package, _, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.msg'), name)


def _offered(info) -> dict:
    from pmsm_control.logs.writer import qos_entry
    q = info.qos_profile
    return qos_entry(history=q.history, depth=q.depth, reliability=q.reliability,
                     durability=q.durability, deadline_ns=q.deadline.nanoseconds,
                     lifespan_ns=q.lifespan.nanoseconds, liveliness=q.liveliness,
                     liveliness_lease_duration_ns=q.liveliness_lease_duration.nanoseconds,
                     avoid_ros_namespace_conventions=q.avoid_ros_namespace_conventions)


def _make_node():
    from rcl_interfaces.msg import ParameterDescriptor
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    from pmsm_control.logs.writer import COMPRESSION, BagWriter, TopicInfo

    class McapRecorder(Node):
        def __init__(self):
            super().__init__('mcap_recorder')
            stamp = datetime.datetime.now().strftime('%Y_%m_%d-%H_%M_%S')
            # dynamic typing: `max_bag_duration:=10` (an integer) is as good as 10.0;
            # check_number below does the validation with one clear message.
            any_type = ParameterDescriptor(dynamic_typing=True, read_only=True)
            p = {name: self.declare_parameter(name, default, any_type).value
                 for name, default in (
                ('topics', DEFAULT_TOPICS), ('output', f'pmsm_{stamp}'),
                ('max_bag_size', 0), ('max_bag_duration', 0.0),
                ('chunk_size', 768 * 1024), ('chunk_interval', 0.25),
                ('compression', 'zstd'), ('qos_depth', 5000), ('discovery_period', 0.1))}
            topics = p['topics']
            if isinstance(topics, str):
                topics = topics.split(',')
            if not isinstance(topics, (list, tuple)) or \
                    not all(isinstance(t, str) for t in topics):
                raise ConfigError('topics', f'must be a list of topic names, got {topics!r}')
            self.topics = []
            for t in (t for t in map(str.strip, topics) if t):
                try:        # relative and private names resolve in this node's namespace
                    name = self.resolve_topic_name(t)
                except Exception as exc:  # noqa: BLE001 - rclpy's invalid-name exceptions
                    raise ConfigError('topics', f'{t!r} is not a valid topic name '
                                      f'({str(exc).splitlines()[0]})') from None
                if name not in self.topics:
                    self.topics.append(name)
            for key in ('output', 'compression'):
                if not isinstance(p[key], str):
                    raise ConfigError(key, f'must be a string, got {p[key]!r}')
            if not self.topics:
                raise ConfigError('topics', 'must name at least one topic')
            check_number('max_bag_size', p['max_bag_size'], minimum=0)
            check_number('max_bag_duration', p['max_bag_duration'], minimum=0)
            check_number('chunk_size', p['chunk_size'], minimum=1024)
            self.chunk_interval = check_number('chunk_interval', p['chunk_interval'],
                                               minimum=0.0, maximum=60.0, strict=True)
            self.depth = int(check_number('qos_depth', p['qos_depth'], minimum=1))
            period = check_number('discovery_period', p['discovery_period'], minimum=0.01)
            if p['compression'] not in COMPRESSION:
                raise ConfigError('compression', f"must be one of {sorted(COMPRESSION)}, "
                                  f"got {p['compression']!r}")
            if not p['output']:
                raise ConfigError('output', 'must be a directory path')
            try:
                self.writer = BagWriter(p['output'], max_file_size=p['max_bag_size'],
                                        max_file_duration=p['max_bag_duration'],
                                        chunk_size=p['chunk_size'],
                                        compression=p['compression'])
            except FileExistsError:
                raise ConfigError('output', f"{p['output']} exists already; "
                                  'choose a new bag directory') from None
            except OSError as exc:
                raise ConfigError('output', f"cannot create {p['output']} "
                                  f'({exc.strerror})') from None
            self.queue: collections.deque = collections.deque()
            self.received = 0   # messages written
            self.error: str | None = None
            self.subs = {}
            self._reliable = {True: ReliabilityPolicy.RELIABLE,
                              False: ReliabilityPolicy.BEST_EFFORT}
            self._durable = {True: DurabilityPolicy.TRANSIENT_LOCAL,
                             False: DurabilityPolicy.VOLATILE}
            self._qos = lambda reliable, durable: QoSProfile(
                history=HistoryPolicy.KEEP_LAST, depth=self.depth,
                reliability=self._reliable[reliable], durability=self._durable[durable])
            self._topic_info = TopicInfo
            self._seq: dict[str, int] = {}
            # what a SIGKILL can lose: the open chunk, and what waits for its write
            self._flush_period = max(self.chunk_interval - WRITE_GAP, 0.0)
            self._next_flush = time.monotonic() + self._flush_period
            from pmsm_control.nodes.ros_msgs import steady_timer
            self.timer = steady_timer(self, period, self._discover)
            self.now = self._log_clock()
            self.get_logger().info(f'recording {self.topics} into {self.writer.bag_dir}/')

        def _discover(self) -> None:
            from pmsm_control.nodes.ros_msgs import CLOCK_TOPIC, clock_ns
            for topic in self.topics:
                if topic in self.subs:
                    continue
                infos = self.get_publishers_info_by_topic(topic)
                if not infos:
                    continue
                types = sorted({i.topic_type for i in infos})
                if len(types) > 1:
                    self.get_logger().error(f'{topic}: publishers disagree on the type '
                                            f'{types}; not recording it')
                    self.subs[topic] = None
                    continue
                try:
                    cls = _message_class(types[0])
                    info = self._topic_info(topic, types[0], [_offered(i) for i in infos],
                                            str(infos[0].topic_type_hash))
                    from pmsm_control.logs.msgdefs import msg_definition
                    info.definition = msg_definition(types[0])
                except Exception as exc:  # noqa: BLE001 - unknown type: skip, say why
                    self.get_logger().error(f'{topic}: cannot record type {types[0]} ({exc})')
                    self.subs[topic] = None
                    continue
                reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE
                               for i in infos)
                durable = all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                              for i in infos)
                self.queue.append(info)   # declared (in write_pending) before its messages
                append, clock = self.queue.append, self.now

                # Wall clock: a one-argument callback (rclpy's EventsExecutor cannot
                # pass message info, SystemError in 7.1.6), the log time taken here, as
                # rosbag2 takes node->now() in its callback; publish time = log time.
                # The callback only appends (deque.append is atomic): 1 kHz x 9 topics
                # leaves no CPU to spare. Simulated time: the reception time, turned
                # into simulated time when written (logs/sim_time.py).
                if self.sim is None:
                    def on_message(data, topic=topic):
                        append((topic, clock(), data))
                elif topic == CLOCK_TOPIC:      # recorded, and a second source of time
                    def on_message(data, info, topic=topic, tick=self.sim.clock):
                        tick(info['source_timestamp'], clock_ns(data))
                        append((topic, info['source_timestamp'], data))
                else:
                    def on_message(data, info, topic=topic):
                        append((topic, info['source_timestamp'], data))
                self.subs[topic] = self.create_subscription(
                    cls, topic, on_message, self._qos(reliable, durable), raw=True)
                self.get_logger().info(f'{topic}: recording {types[0]} '
                                       f"({'reliable' if reliable else 'best effort'})")
            if all(t in self.subs for t in self.topics):
                self.timer.cancel()   # every topic found: stop polling the graph

        def _log_clock(self):
            """The node's clock as log time [ns]: the system clock; or with use_sim_time
            None, and ``self.sim`` maps reception times to the simulated time of /clock
            (logs/sim_time.py), as rosbag2 stamps. rclpy's time source keeps only the
            newest /clock (keep last 1, best effort): the recorder takes every /clock
            message itself (reliable, as deep as its other subscriptions), with the
            time DDS received it."""
            self.sim = None
            self.clock_drained_ns = 0    # when take_all last found no /clock to take
            if not self.get_parameter('use_sim_time').value:
                return time.time_ns
            from rosgraph_msgs.msg import Clock

            from pmsm_control.logs.sim_time import SimTimeStamps
            from pmsm_control.nodes.ros_msgs import CLOCK_TOPIC, clock_ns
            self.sim = sim = SimTimeStamps()

            def on_clock(data, info):
                sim.clock(info['source_timestamp'], clock_ns(data))
            self._clock_sub = self.create_subscription(
                Clock, CLOCK_TOPIC, on_clock, self._qos(True, False), raw=True)
            return None

        def write_pending(self, final: bool = False) -> None:
            """Write what the callbacks queued; close a chunk every chunk_interval.
            Simulated time: in the order taken, up to the first message whose time is
            not known yet (``SimTimeStamps.resolve``); ``final``: everything."""
            w, q = self.writer, self.queue
            seq = self._seq
            sim, drained = self.sim, self.clock_drained_ns
            try:
                while q:
                    item = q[0]
                    if type(item) is tuple:
                        t = item[1]
                        if sim is not None:
                            t = sim.resolve(t, drained, final)
                            if t is None:
                                break
                        q.popleft()
                        n = seq[item[0]] = seq.get(item[0], 0) + 1
                        w.write(item[0], t, item[2], t, n)
                        self.received += 1
                    else:
                        q.popleft()
                        w.add_topic(item)
                now = time.monotonic()
                if now >= self._next_flush:
                    w.flush()     # a complete chunk on disk at least every interval
                    self._next_flush = now + self._flush_period
            except Exception as exc:  # noqa: BLE001 - e.g. disk full: stop, say why
                self.error = f'writing {w.bag_dir} failed: {exc}'

        def take_all(self, limit: int = 256) -> int:
            """Simulated time: take up to ``limit`` messages from each subscription
            (with their message info) and run its callback; the number taken. The
            order does not matter: each message is stamped by its reception time."""
            n = 0
            for sub in [self._clock_sub, *self.subs.values()]:
                if sub is None:
                    continue
                try:
                    with sub.handle:
                        take, cls = sub.handle.take_message, sub.msg_type
                        for _ in range(limit):
                            got = take(cls, True)
                            if got is None:
                                if sub is self._clock_sub:   # every /clock received so far
                                    self.clock_drained_ns = time.time_ns()
                                break
                            sub.callback(*got)
                            n += 1
                except Exception:  # noqa: BLE001 - destroyed at shutdown: nothing to take
                    continue
            return n

        @property
        def taken(self) -> int:
            """Messages taken from DDS so far (written or queued)."""
            return self.received + len(self.queue)

        def finish(self) -> None:
            """Stop receiving, write what is queued, finish the file."""
            for sub in self.subs.values():
                if sub is not None:
                    try:
                        self.destroy_subscription(sub)
                    except Exception:  # noqa: BLE001 - context already shut down
                        pass
            self.write_pending(final=True)
            if self.error is not None:
                self.get_logger().error(self.error)
                return
            self.writer.close()
            counts = ', '.join(f'{t} {n}' for t, n in self.writer.counts.items())
            self.get_logger().info(
                f'finished {self.writer.bag_dir}/ ({len(self.writer.files)} file(s), '
                f'{self.received} messages: {counts or "none"})')

    return McapRecorder


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv if argv is None else argv
    if '--recover' in argv[1:]:
        from pmsm_control.logs.recover import main as recover_main
        return recover_main(argv[1:])
    from pmsm_control.nodes.stacks import dump_stacks_on_signal
    dump_stacks_on_signal()            # kill -USR1: every thread's stack to stderr
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    # Signals are handled here, not by rclpy, so that SIGINT and SIGTERM both end in
    # the same orderly finish (drain the queue, write the summary) on the main thread.
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        node = _make_node()()
    except ConfigError as exc:
        print(f'error: {exc}', file=sys.stderr)
        rclpy.try_shutdown()
        return EXIT_BAD_INPUT
    try:
        if node.sim is not None:
            # the message info (reception times) of simulated-time recording: only
            # the wait-set executor passes it (rclpy 7.1.6)
            raise ImportError
        from rclpy.experimental import EventsExecutor
        executor = EventsExecutor()
    except ImportError:
        from rclpy.executors import SingleThreadedExecutor
        executor = SingleThreadedExecutor()
    executor.add_node(node)
    # The executor runs on the main thread in short slices so that the Python signal
    # handlers above run within 0.1 s (EventsExecutor is the faster of rclpy's
    # executors; it does not run timers when spun from a second thread).
    spin = executor.spin_once
    if node.sim is not None:
        def spin(timeout_sec):
            # the wait-set executor takes one message per spin, too slow for 10 kHz:
            # take what DDS holds straight from the subscriptions, then spin (graph
            # polling, and a wait for the next message when nothing was there)
            executor.spin_once(timeout_sec=0.0 if node.take_all() else timeout_sec)
    try:
        next_write = 0.0
        while not stop.is_set() and node.error is None and rclpy.ok():
            spin(timeout_sec=WRITE_GAP)
            # Write in batches (every 20 ms or 512 messages): spin_once returns after
            # each event, and a call per message would cost more than the write.
            if len(node.queue) >= 512 or time.monotonic() >= next_write:
                node.write_pending()
                next_write = time.monotonic() + 0.02
        # Take what DDS has already delivered before unsubscribing: spin on until no
        # message arrived for 0.1 s (at most DRAIN_S).
        deadline, last = time.monotonic() + DRAIN_S, -1
        while time.monotonic() < deadline and node.taken != last and rclpy.ok():
            last = node.taken
            end = time.monotonic() + 0.1
            while time.monotonic() < end:
                spin(timeout_sec=0.02)
                node.write_pending()
    except (ExternalShutdownException, KeyboardInterrupt):
        pass   # the context was shut down (node shutdown): finish all the same
    executor.shutdown(timeout_sec=2.0)
    node.finish()
    error = node.error
    node.destroy_node()
    rclpy.try_shutdown()
    if error:
        print(f'error: {error}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
