"""Which drive samples a sampled loop answers: sequence, duplicates, restarts, staleness.

Every loop that answers /drive/state samples with /drive/command (speed_controller's
``SpeedLoop``, identify's ``Session``) must treat the drive's samples alike, so the
rules live here once:

- a sample whose seq is not newer than the last one is a duplicate or a reordered
  sample and gets no answer; one far behind (``REORDER_WINDOW``) is a restarted
  source, taken and counted; a jump forward counts the lost samples;
- ``check_stale(timeout)`` (called by a watchdog, off the sample path) reports a
  source silent for longer than ``timeout`` (once, when it becomes stale); after a
  stale period any seq is taken: the source may have restarted;
- ``finite(fb)``: a measurement with a non-finite speed or current must not reach a
  law or an estimator.

The counters go into a dict the owner shares (its diagnostics report them), the
events to ``on_event(level, text, throttle_key)``. No ROS import; not thread-safe
by itself (the owner serializes calls).
"""
from __future__ import annotations

import math
import time
from typing import Callable

from pmsm_control.drive_interface import DriveFeedback

#: a seq this far behind the newest is a restarted source, not a reordered sample
REORDER_WINDOW = 100

#: the counters this gate keeps in its owner's dict
GATE_COUNTERS = ('samples', 'seq_gaps', 'dropped_reordered', 'dropped_duplicate',
                 'seq_resets', 'stale_faults')

#: on_event(level, text, throttle_key): level 'info', 'warning' or 'error'
EventSink = Callable[[str, str, 'str | None'], None]


def _ignore(level: str, text: str, throttle_key: str | None) -> None:
    pass


def finite(fb: DriveFeedback) -> bool:
    """The sample's speed and currents are finite numbers."""
    return math.isfinite(fb.omega) and math.isfinite(fb.i_d) and math.isfinite(fb.i_q)


class SampleGate:
    """See the module docstring. ``count``: the owner's counter dict (keys added)."""

    def __init__(self, count: dict | None = None, on_event: EventSink = _ignore,
                 monotonic: Callable[[], float] = time.monotonic):
        self.count = count if count is not None else {}
        for key in GATE_COUNTERS:
            self.count.setdefault(key, 0)
        self._on_event = on_event
        self._monotonic = monotonic
        self.last_seq: int | None = None
        self.last_rx = 0.0           # monotonic time of the last accepted sample
        self.stale = False
        #: samples lost just before the last accepted one (0: it follows its
        #: predecessor; -1: unknown, after a restart of the source or a stale period)
        self.gap = 0
        #: the last accepted sample ended a stale period
        self.resumed = False

    def admit(self, fb: DriveFeedback) -> bool:
        """True: a new sample to answer; False: a duplicate or reordered one (no answer)."""
        seq, last = fb.seq, self.last_seq
        self.gap = 0
        self.resumed = False
        if last is not None and not self.stale:
            if seq <= last:
                if seq == last:
                    self.count['dropped_duplicate'] += 1
                    return False
                if seq > last - REORDER_WINDOW:
                    self.count['dropped_reordered'] += 1
                    return False
                self.count['seq_resets'] += 1          # the source restarted its counter
                self.gap = -1
                self._on_event('warning', f'seq jumped back from {last} to {seq}: source '
                               'restarted, resynchronising', None)
            elif seq > last + 1:
                self.gap = seq - last - 1
                self.count['seq_gaps'] += self.gap
        elif last is not None:
            self.gap = -1                              # after a stale period: unknown
        self.last_seq = seq
        self.last_rx = self._monotonic()
        self.count['samples'] += 1
        if self.stale:
            self.stale = False
            self.resumed = True
        return True

    def check_stale(self, timeout: float) -> float | None:
        """The age [s] of the last sample when the source has been silent for more
        than ``timeout`` and just became stale (counted and reported once); None
        otherwise (samples coming, nothing received yet, or already stale)."""
        if self.last_seq is None or self.stale:
            return None
        age = self._monotonic() - self.last_rx
        if age <= timeout:
            return None
        self.stale = True
        self.count['stale_faults'] += 1
        return age

    def silent_for(self) -> float:
        """Seconds since the last accepted sample (inf before the first)."""
        if self.last_seq is None:
            return math.inf
        return self._monotonic() - self.last_rx
