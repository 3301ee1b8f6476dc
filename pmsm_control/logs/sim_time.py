"""Log times on the simulated clock, from the times messages were published.

A recorder on simulated time stamps a message with the /clock time current when it
was sent, as rosbag2 takes ``node->now()`` when it arrives. Taking "current" as "the
latest /clock the callbacks have seen" is not enough behind a lockstep loop: an
executor with a backlog runs each topic's queue in bursts (measured with rclpy's
EventsExecutor: 500 /clock messages, then 500 /drive/state ones), and the stamps end
up hundreds of simulated milliseconds off their samples. DDS reception times are no
better: a reliable reader that lost a sample (a full shared-memory queue behind a
lagging recorder) holds that writer's later samples until it is sent again, and then
receives them all at once. So the recorder keeps, for every /clock message, the
publisher's ``source_timestamp`` (message info; the system clock, one machine) and its
simulated time; a message published at wall time s gets the simulated time of the
last /clock published at or before s, whatever order and delay it arrived with. In
lockstep that is exact: /clock k goes out before sample k, and sample k, the command
answering it and a setpoint published while the simulation holds at t_k all go out
before /clock k+1. Publishers on other machines would need synchronised clocks.

A message published after the newest /clock taken so far waits (``resolve`` returns
None) until a later /clock has been taken, or until the reader found no /clock left
to take ``hold_ns`` after the message was published (``drained``: the clock stands
still, a held simulation or the end of a run; the hold leaves a lost /clock sample
the time to be sent again). Nothing here
imports ROS.
"""
from __future__ import annotations

import bisect

#: a message waits at most this long for a later /clock: longer than Fast DDS's default
#: heartbeat period (3 s), after which a reader that lost a /clock sample gets it again
HOLD_NS = 3_500_000_000
WINDOW_NS = 60_000_000_000   # /clock messages kept: those published in the last 60 s


class SimTimeStamps:
    """Publication time [ns, system clock] -> simulated time [ns] (module docstring)."""

    def __init__(self, hold_ns: int = HOLD_NS, window_ns: int = WINDOW_NS):
        self.hold_ns, self.window_ns = int(hold_ns), int(window_ns)
        self._sent: list[int] = []     # publication times of the /clock messages, ascending
        self._sim: list[int] = []    # ... and their simulated times
        self._pruned = False

    def clock(self, sent_ns: int, sim_ns: int) -> None:
        """A /clock message with simulated time ``sim_ns``, published at ``sent_ns``."""
        if not self._sent or sent_ns >= self._sent[-1]:
            self._sent.append(sent_ns)
            self._sim.append(sim_ns)
        else:                        # taken out of publication order (a second /clock reader)
            i = bisect.bisect_right(self._sent, sent_ns)
            self._sent.insert(i, sent_ns)
            self._sim.insert(i, sim_ns)
        if len(self._sent) > 1024 and self._sent[0] < self._sent[-1] - 2 * self.window_ns:
            cut = bisect.bisect_left(self._sent, self._sent[-1] - self.window_ns)
            del self._sent[:cut], self._sim[:cut]
            self._pruned = True

    def resolve(self, sent_ns: int, drained_ns: int, force: bool = False) -> int | None:
        """Simulated time of a message published at ``sent_ns``; None: ask again later (a
        /clock published before it may not have been taken yet). ``drained_ns``: the
        latest time the reader found no /clock to take; ``force``: no waiting (the
        recording ends). Before the first /clock: 0, as rosbag2."""
        if not force and (not self._sent or sent_ns > self._sent[-1]) \
                and drained_ns - sent_ns < self.hold_ns:
            return None
        i = bisect.bisect_right(self._sent, sent_ns) - 1
        if i < 0:   # before the first /clock, or before the window (the oldest kept)
            return self._sim[0] if self._pruned else 0
        return self._sim[i]
