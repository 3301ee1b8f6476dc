"""Pairing the two feedback frames of one inverter sample into one consistent snapshot.

The measurement of sample t_k is DriveFeedbackMotion(k) + DriveFeedbackCurrent(k)
with the same counter k mod 256 (DESIGN.md, "Timing of one sample"); a Sample never
mixes two inverter samples. No ROS and no python-can import.
"""
from __future__ import annotations

from pmsm_control.drive_can.counters import counter_delta
from pmsm_control.drive_can.protocol import Current, Motion, Sample


class SampleAssembler:
    """Pairs DriveFeedbackMotion and DriveFeedbackCurrent of one sample.

    ``add(frame)`` returns a Sample when the other half with the same counter is
    already there, else None. A half whose partner never comes is dropped when a
    half of another sample replaces it (``unpaired`` counts them), so a Sample never
    mixes two inverter samples.
    """

    def __init__(self):
        self._motion: Motion | None = None
        self._current: Current | None = None
        self.unpaired = 0

    def reset(self) -> None:
        self._motion = self._current = None

    def add(self, frame: Motion | Current) -> Sample | None:
        is_motion = isinstance(frame, Motion)
        other = self._current if is_motion else self._motion
        if other is not None and other.counter == frame.counter:
            m, c = (frame, other) if is_motion else (other, frame)
            self._motion = self._current = None
            return Sample(m.counter, m.omega, m.theta, c.i_d, c.i_q, c.applied)
        if other is not None:
            # Halves of two samples: the older one can never be completed.
            self.unpaired += 1
            if counter_delta(frame.counter, other.counter) < 0:
                return None                      # ``frame`` is the older one
            if is_motion:
                self._current = None
            else:
                self._motion = None
        if (self._motion if is_motion else self._current) is not None:
            self.unpaired += 1                   # same half again: keep the newest
        if is_motion:
            self._motion = frame
        else:
            self._current = frame
        return None
