#!/usr/bin/env python3
"""Does rclpy's publish keep the GIL? A publishing thread against a stalled one, same run.

    tools/run-local .venv/bin/python benchmarks/bench_publish_gil.py [rows]

For each variant a child process runs two threads for 5 s: thread A spins and
records every stall of its own longer than 30 us; thread B publishes a
Float64MultiArray of ``rows`` doubles (default 450) every 10 ms. Variants: ``none``
(B only sleeps: the baseline of A's stalls), ``msg`` and ``bytes`` (the message, or
it pre-serialized) to a subscriber in another process, and ``msg`` with no
subscriber. Printed: B's publish time p50/p99 and A's stalls p50/p99/max. Stalls of
A far above the baseline mean the publish keeps the GIL (docs/drive_stack.md,
"Where the loop's tail comes from"). Loopback only: children inherit
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, set here where unset.
"""
import sys, time, threading, subprocess, os
from array import array
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy
from std_msgs.msg import Float64MultiArray
from rclpy.serialization import serialize_message

QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)

if sys.argv[1:] == ['sub']:
    rclpy.init(); n = Node('gil_sub'); got = [0]
    n.create_subscription(Float64MultiArray, '/gil_test', lambda m: got.__setitem__(0, got[0] + 1), QOS)
    try:
        rclpy.spin(n)
    except BaseException:
        pass
    sys.exit(0)

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
if len(sys.argv) < 3 or sys.argv[1] not in ('none', 'msg', 'bytes'):
    rows_arg = sys.argv[1] if len(sys.argv) > 1 else '450'
    for variant in (['none', '--remote'], ['msg', '--remote'], ['bytes', '--remote'], ['msg']):
        subprocess.run([sys.executable, __file__, variant[0], rows_arg, *variant[1:]], check=True)
    sys.exit(0)
sys.setswitchinterval(0.0001)     # drive_stack's, in real time
mode = sys.argv[1]   # 'none', 'msg', 'bytes'
rows = int(sys.argv[2]) if len(sys.argv) > 2 else 450
rclpy.init(); n = Node('gil_pub')
pub = n.create_publisher(Float64MultiArray, '/gil_test', QOS)
sub = None
if '--remote' in sys.argv:
    sub = subprocess.Popen([sys.executable, __file__, 'sub'])
    t0 = time.monotonic()
    while pub.get_subscription_count() < 1 and time.monotonic() - t0 < 20:
        time.sleep(0.05)
    time.sleep(1.0)
msg = Float64MultiArray(); msg.data = array('d', [0.5] * rows)
raw = serialize_message(msg)
stop = threading.Event(); durations = []

def publisher():
    while not stop.is_set():
        t = time.perf_counter()
        if mode == 'msg':
            m = Float64MultiArray(); m.data = array('d', [0.5] * rows); pub.publish(m)
        elif mode == 'bytes':
            pub.publish(raw)
        durations.append(time.perf_counter() - t)
        time.sleep(0.01)

b = threading.Thread(target=publisher, daemon=True); b.start()
gaps = []
end = time.perf_counter() + 5.0
last = time.perf_counter()
while last < end:
    now = time.perf_counter()
    d = now - last
    if d > 30e-6:
        gaps.append(d)
    last = now
stop.set(); b.join()
durations.sort(); gaps.sort()
def pct(v, q):
    return v[min(len(v) - 1, int(q * len(v)))] * 1e6 if v else 0.0
print(f'{mode:6s} remote={sub is not None} rows={rows}: publish p50 {pct(durations,.5):.0f} us p99 {pct(durations,.99):.0f} us; '
      f'thread-A gaps > 30 us: {len(gaps)} in 5 s, p50 {pct(gaps,.5):.0f} us, p99 {pct(gaps,.99):.0f} us, max {pct(gaps,1):.0f} us')
if sub:
    sub.terminate(); sub.wait()
rclpy.shutdown()
