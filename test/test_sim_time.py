"""logs/sim_time.py: a message gets the simulated time of the last /clock received
before it, whatever order the recorder took them in."""
from pmsm_control.logs.sim_time import SimTimeStamps

MS = 1_000_000


def test_a_message_gets_the_clock_received_last_before_it_in_any_taking_order():
    s = SimTimeStamps(hold_ns=100 * MS)
    # /clock k (simulated k ms) received at wall 10 k ms; taken as a burst, out of order
    for k in (0, 1, 2, 5, 3, 4):
        s.clock(10 * k * MS, k * MS)
    assert s.resolve(25 * MS, 0) == 2 * MS      # between the ticks 2 and 3
    assert s.resolve(30 * MS, 0) == 3 * MS      # at a tick: that tick
    assert s.resolve(-1, 0) == 0                # before the first /clock: 0, as rosbag2


def test_a_message_after_the_newest_clock_waits_until_the_clock_queue_is_seen_empty():
    s = SimTimeStamps(hold_ns=100 * MS)
    s.clock(0, 0)
    s.clock(10 * MS, MS)
    # received after the newest /clock taken: a later one may still be in the queue
    assert s.resolve(15 * MS, drained_ns=50 * MS) is None
    s.clock(20 * MS, 2 * MS)                     # it was: the message is between 1 and 2
    assert s.resolve(15 * MS, drained_ns=50 * MS) == MS
    # the clock stands still (a held simulation): once no /clock was left to take a
    # hold after the message, it gets the newest one
    assert s.resolve(30 * MS, drained_ns=100 * MS) is None
    assert s.resolve(30 * MS, drained_ns=130 * MS) == 2 * MS
    assert s.resolve(30 * MS, drained_ns=0, force=True) == 2 * MS   # end of the recording


def test_only_the_last_window_of_clock_messages_is_kept():
    s = SimTimeStamps(hold_ns=MS, window_ns=100 * MS)
    for k in range(5000):
        s.clock(k * MS, k * 1000)
    assert len(s._sent) < 1500
    assert s.resolve(4999 * MS, 0) == 4999 * 1000
    assert s.resolve(0, 0) == s._sim[0] > 0     # older than the window: the oldest kept
