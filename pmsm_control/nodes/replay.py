"""replay: publish a recorded log back on its topics with the recorded timing.

    replay LOG [--rate R] [--start-offset S] [--topics /a,/b] [--loop]
               [--wait-for-subscribers] [--delay S] [--schedule FILE] [--clock [HZ]]

LOG: a bag directory or an .mcap file (ours or ``ros2 bag record``'s). The message
type of each topic is the name of its schema (``std_msgs/msg/Float64``); the raw
CDR bytes from the file are published through a publisher of that type, so every ROS
tool (and our own nodes) receives them as if the original publisher were back. The
publisher QoS is the recorded offer (reliability and durability of the recorded
publishers, keep-last ``--depth``). Message i is published at
``start + (t_i - t_0) / rate`` (t: log times; t_0: the first message at or after the
start offset), on absolute deadlines so the timing does not drift: deadline_i =
wall_0 + round((t_i - t_0) / rate) in integer nanoseconds of the monotonic clock,
never published before it. ``--schedule FILE`` writes, per published message, its
pass, topic, log time, deadline and publish time (CSV, ns), e.g. to see how late a
loaded machine publishes, or to check --rate exactly.

``--clock [HZ]`` (``ros2 bag play --clock``): publish /clock (rosgraph_msgs/Clock) with
the log time being played, HZ times per wall second (default 40) and once before the
first message, never ahead of the next message's log time; nodes with use_sim_time
(and a recorder) then run on the log's own time base, also at ``--rate`` other than 1.
"""
from __future__ import annotations

import argparse
import importlib
import signal
import sys
import threading
import time

from pmsm_control.config_errors import EXIT_BAD_INPUT, ConfigError, check_number


def parse_args(argv):
    p = argparse.ArgumentParser(prog='replay', description=__doc__.split('\n\n')[0])
    p.add_argument('log', help='bag directory or .mcap file')
    p.add_argument('--rate', type=float, default=1.0, help='playback speed factor (1 = real time)')
    p.add_argument('--start-offset', type=float, default=0.0,
                   help='skip the first S seconds of the log')
    p.add_argument('--topics', default='', help='comma-separated topics to replay (default all)')
    p.add_argument('--loop', action='store_true', help='start over at the end, until stopped')
    p.add_argument('--wait-for-subscribers', action='store_true',
                   help='wait until every replayed topic has a matched subscriber')
    p.add_argument('--wait-timeout', type=float, default=30.0,
                   help='seconds to wait for subscribers (default 30)')
    p.add_argument('--delay', type=float, default=0.2,
                   help='seconds between creating the publishers and the first message '
                        '(lets discovery complete, default 0.2)')
    p.add_argument('--depth', type=int, default=100, help='publisher queue depth (default 100)')
    p.add_argument('--schedule', metavar='FILE', default='',
                   help='write each message\'s pass, topic, log time, deadline and publish '
                        'time [ns, monotonic clock] to FILE (CSV)')
    p.add_argument('--clock', type=float, nargs='?', const=40.0, metavar='HZ',
                   help='publish /clock with the log time being played, HZ times per wall '
                        'second (default 40, as ros2 bag play --clock)')
    args = p.parse_args(argv)
    if args.clock is not None:
        check_number('--clock', args.clock, minimum=0.0, maximum=10_000.0, strict=True)
    check_number('--rate', args.rate, minimum=0.0, strict=True)
    check_number('--start-offset', args.start_offset, minimum=0.0)
    check_number('--delay', args.delay, minimum=0.0)
    check_number('--depth', args.depth, minimum=1)
    args.topics = {t.strip() for t in args.topics.split(',') if t.strip()}
    return args


def scan(path: str, topics: set):
    """Channels of the log (topic -> (type, qos yaml)), its first log time, its count.

    Indexed chunks are summarised from their message indexes (no per-message work),
    so the pre-pass over a long log takes a fraction of the replay itself.
    """
    from pmsm_control.logs.reader import McapFile, log_files

    files, notes = log_files(path)
    channels, first, count = {}, None, 0
    for f in files:
        mf = McapFile(f)
        try:
            for item in mf.items(indexed=True):
                if len(item) == 2:
                    pairs = [(mf.channels[c], idx[:, 0]) for c, idx in item[1].items()]
                else:
                    pairs = [(mf.channels[item[0]], [item[1]])] if item[0] in mf.channels \
                        else []
                for ch, times in pairs:
                    if (topics and ch.topic not in topics) or not len(times):
                        continue
                    channels.setdefault(ch.topic, (ch.type,
                                                   ch.metadata.get('offered_qos_profiles', '')))
                    t = int(min(times))
                    first = t if first is None else min(first, t)
                    count += len(times)
        finally:
            notes.extend(mf.warnings)
            mf.close()
    if not channels:
        what = f'none of the topics {sorted(topics)}' if topics else 'no messages'
        raise ConfigError(path, f'{what} in the log')
    return channels, first, count, notes


def _qos(qos_yaml: str, depth: int):
    import yaml
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    profiles = yaml.safe_load(qos_yaml) if qos_yaml else None
    first = profiles[0] if isinstance(profiles, list) and profiles else {}
    best_effort = str(first.get('reliability', '')) in ('best_effort', '2')
    latched = str(first.get('durability', '')) in ('transient_local', '1')
    return QoSProfile(depth=depth,
                      reliability=ReliabilityPolicy.BEST_EFFORT if best_effort
                      else ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                      else DurabilityPolicy.VOLATILE)


def _message_class(type_name: str):
    package, _, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.msg'), name)


SCHEDULE_HEADER = 'pass,topic,log_time_ns,deadline_ns,published_ns\n'


def open_schedule(path: str):
    """The --schedule file with its header, line-buffered (a reader sees each row as it
    is written); None without one."""
    if not path:
        return None
    try:
        f = open(path, 'w', buffering=1)
    except OSError as exc:
        raise ConfigError('--schedule', f'{path}: {exc.strerror}') from None
    f.write(SCHEDULE_HEADER)
    return f


def play(node, args, channels, t_first, stop: threading.Event, schedule=None,
         pass_no: int = 0) -> dict:
    """Publish once through the log; return per-topic counts. ``schedule``: a text file
    that gets one CSV row per published message (SCHEDULE_HEADER)."""
    from pmsm_control.logs.reader import iter_raw

    counts = {t: 0 for t in node.pubs}
    start_ns = t_first + int(args.start_offset * 1e9)
    t0_ns, wall0 = None, None
    clock = getattr(node, 'clock_pub', None)
    tick_ns = round(1e9 / args.clock) if clock is not None else None
    next_tick = 0
    for ch, log_time, _pub, _seq, buf, s, e in iter_raw(args.log):
        pub = node.pubs.get(ch.topic)
        if pub is None or log_time < start_ns:
            continue
        if t0_ns is None:
            t0_ns, wall0 = log_time, time.monotonic_ns()
        deadline = wall0 + round((log_time - t0_ns) / args.rate)
        while True:
            now = time.monotonic_ns()
            if tick_ns is not None and now >= next_tick:
                # the time being played, never past the message still to come
                played = t0_ns + round((now - wall0) * args.rate)
                clock.publish(_clock_msg(min(played, log_time)))
                next_tick = now + tick_ns
            left = deadline - now
            if left <= 0:
                break
            if tick_ns is not None:
                left = min(left, max(next_tick - now, 0))
            if stop.wait(left * 1e-9):
                break                         # (a wait may end a hair early: loop again)
        if stop.is_set():
            break
        published = time.monotonic_ns()
        pub.publish(bytes(buf[s:e]))
        counts[ch.topic] += 1
        if schedule is not None:
            schedule.write(f'{pass_no},{ch.topic},{log_time},{deadline},{published}\n')
    return counts


def _clock_msg(t_ns: int):
    from rosgraph_msgs.msg import Clock
    m = Clock()
    m.clock.sec, m.clock.nanosec = divmod(int(t_ns), 1_000_000_000)
    return m


def main(argv=None) -> int:
    import rclpy
    from rclpy.duration import Duration
    from rclpy.signals import SignalHandlerOptions
    from rclpy.utilities import remove_ros_args

    argv = sys.argv if argv is None else argv
    try:
        args = parse_args(remove_ros_args(argv)[1:])
        channels, t_first, total, notes = scan(args.log, args.topics)
        schedule = open_schedule(args.schedule)
    except ConfigError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    for note in notes:
        print(f'warning: {note}', file=sys.stderr)
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    node = rclpy.create_node('replay')
    node.pubs = {}
    for topic, (type_name, qos_yaml) in sorted(channels.items()):
        try:
            cls = _message_class(type_name)
        except (ImportError, AttributeError, ValueError):
            node.get_logger().warn(f'{topic}: type {type_name!r} is not installed; skipped')
            continue
        node.pubs[topic] = node.create_publisher(cls, topic, _qos(qos_yaml, args.depth))
    if args.clock is not None:
        from rosgraph_msgs.msg import Clock

        from pmsm_control.nodes.ros_msgs import CLOCK_QOS, CLOCK_TOPIC
        node.clock_pub = node.create_publisher(Clock, CLOCK_TOPIC, CLOCK_QOS)
    if args.wait_for_subscribers:
        deadline = time.monotonic() + args.wait_timeout
        while any(p.get_subscription_count() == 0 for p in node.pubs.values()):
            if stop.wait(0.01) or time.monotonic() > deadline:
                break
    stop.wait(args.delay)
    node.get_logger().info(f'replaying {total} messages on {len(node.pubs)} topics from '
                           f'{args.log} at rate {args.rate:g}')
    totals = {t: 0 for t in node.pubs}
    started = time.monotonic()
    pass_no = 0
    while not stop.is_set():
        for topic, n in play(node, args, channels, t_first, stop, schedule, pass_no).items():
            totals[topic] += n
        pass_no += 1
        if not args.loop:
            break
    if schedule is not None:
        schedule.close()
    for pub in node.pubs.values():
        pub.wait_for_all_acked(Duration(seconds=5))
    node.get_logger().info(
        f'replayed {sum(totals.values())} messages in {time.monotonic() - started:.2f} s: '
        + ', '.join(f'{t} {n}' for t, n in totals.items()))
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
