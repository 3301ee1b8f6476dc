"""The two clocks of the simulated inverter: real time and lockstep (no I/O here).

Both loops drive an ``Inverter`` (model/inverter.py) through two callables the
motor_sim node supplies, so that the same logic runs against a real CAN bus and
against a test double:

- ``send(sample)``: put the feedback of one inverter sample on the bus;
- ``receive(timeout) -> ReceivedCommand | None``: the next *valid* command frame
  (decoded, counter checked), or None when ``timeout`` seconds pass.

Real time (``RealtimeLoop``): the inverter is the clock. A monotonic deadline grid
t_k = t_0 + k Ts; between two deadlines the loop waits for commands (the wait is
the receive timeout, so arrival times are exact) and hands each to the inverter
with its arrival offset, where it takes effect at the next PWM update. At the
deadline it integrates the period and sends sample k + 1. A wake-up later than one
whole period past its deadline means periods were missed: they are integrated
(the plant does not stop) but their feedback is never sent, and ``missed`` counts
them. An enabling command answering a sample more than the inverter's
``max_command_age`` periods old does not enable a drive whose gates are off
(``too_old``, model/inverter.py).
``latencies`` collects, per answered sample, the time from sending its
feedback to receiving the command that answers it; ``send_lateness`` the time from
each deadline to the feedback it sent.

The idle slot (``on_idle``): work that is not the loop's (motor_sim's true-state
batches) runs where it delays nothing: right after the period's first command has
been taken, the next being a sample away; a period without a command has no idle
slot. Run at the deadline it would delay the feedback, and while an answer is due it
would delay taking it; a publish to a subscriber in another process takes hundreds
of microseconds with the GIL held (docs/drive_stack.md), so that every thread
sharing this interpreter waits too.

Lockstep (``LockstepLoop``): one period per command, as fast as the loop allows,
deterministic. It sends sample k and waits for the command answering k (``answers
== k mod 256``, enable = 1); that command holds over the whole period (arrival
offset 0, the offline simulator's timing; with the inverter's ``apply_at =
'next_period'`` over the next one, ``computation_delay: 1``) and the period is
integrated. Commands
answering an older sample are ignored. A disable (enable = 0) always acts at once;
it is the answer when it answers sample k (a bridge holding the drive disabled
answers each sample so: the period runs with the gates off, and a disabled or
faulted drive keeps the pace of the loop), and answers nothing otherwise (the
bridge's watchdog disable frames carry the counter of the sample answered last,
drive_can/link.py, never that of the sample still waiting for its answer). If no
answer comes within ``resend_timeout`` the same sample is sent again (a frame may
have been lost), up to ``max_resends`` times; then the period is integrated
without a new command (the inverter holds the last one, and its watchdog counts
simulated time), so a dead controller does not stall the simulation forever.
"""
from __future__ import annotations

import math
import time
from typing import Callable, NamedTuple

from pmsm_control.drive_interface import COUNTER_MODULO
from pmsm_control.model.inverter import Inverter, InverterSample

#: motor_sim's record of one period (/motor_sim/true_state): sample k at t_k, the
#: voltage applied after it (after the circular limit) and the load torque over the
#: period [t_k, t_k + Ts); state and faults as DriveState and Fault bits (drive_interface.py)
ROW_FIELDS = ('k', 't', 'omega', 'theta', 'i_d', 'i_q', 'u_d', 'u_q', 'load_torque',
              'state', 'faults')


class ReceivedCommand(NamedTuple):
    """A valid command frame as the inverter received it."""

    answers: int        # feedback counter it answers (k mod 256)
    u_d: float          # V
    u_q: float          # V
    enable: bool
    arrival: float      # monotonic time of reception [s]
    counter: int = 0    # the command frame's own counter (the inverter's ``applied`` tag)


Send = Callable[[InverterSample], None]
Receive = Callable[[float], 'ReceivedCommand | None']


class _Loop:
    def __init__(self, inverter: Inverter, send: Send, receive: Receive,
                 now: Callable[[], float] = time.monotonic,
                 on_period: Callable[[InverterSample], None] | None = None):
        self.inverter = inverter
        self._send = send
        self._receive = receive
        self.now = now
        # called after each integrated period with the true state it started from (also
        # for periods a late real-time wake-up integrated without sending feedback)
        self._on_period = on_period
        self._sent_at = [math.nan] * COUNTER_MODULO   # send time by feedback counter
        self.latencies: list[float] = []   # feedback sent -> answering command received [s]
        self.periods = 0                   # periods integrated
        self.stale = 0                     # commands answering an older sample

    def _send_sample(self) -> InverterSample:
        sample = self.inverter.sample()
        self._sent_at[sample.k % COUNTER_MODULO] = self.now()
        self._send(sample)
        return sample

    def _advance(self) -> None:
        sample = self.inverter.true_sample() if self._on_period else None
        self.inverter.advance()
        self.periods += 1
        if sample is not None:
            self._on_period(sample)

    def _latency(self, cmd: ReceivedCommand) -> None:
        sent = self._sent_at[cmd.answers % COUNTER_MODULO]
        if not math.isnan(sent):
            self.latencies.append(cmd.arrival - sent)
            self._sent_at[cmd.answers % COUNTER_MODULO] = math.nan   # first answer only


class LockstepLoop(_Loop):
    """One period per answering command (module docstring)."""

    def __init__(self, inverter: Inverter, send: Send, receive: Receive,
                 resend_timeout: float = 0.1, max_resends: int = 5,
                 now: Callable[[], float] = time.monotonic,
                 on_period: Callable[[InverterSample], None] | None = None):
        super().__init__(inverter, send, receive, now, on_period)
        self.resend_timeout = resend_timeout
        self.max_resends = max_resends
        self.resends = 0                   # samples sent again after a timeout
        self.unanswered = 0                # periods integrated without an answer

    def period(self, should_stop: Callable[[], bool] = lambda: False) -> bool:
        """Send sample k, wait for its answer, integrate [t_k, t_k+1).

        Returns False (nothing integrated) if ``should_stop`` became true while waiting.
        """
        sample = self._send_sample()
        want = sample.k % COUNTER_MODULO
        tries = 0
        deadline = self.now() + self.resend_timeout
        while True:
            if should_stop():
                return False
            remaining = deadline - self.now()
            cmd = self._receive(remaining) if remaining > 0 else None
            if cmd is not None:
                if not cmd.enable:            # a disable acts; the answer only for sample k
                    self.inverter.command(0.0, 0.0, False, at=0.0, tag=cmd.counter)
                    if cmd.answers == want:
                        break
                    continue
                if cmd.answers == want:
                    self._latency(cmd)
                    self.inverter.command(cmd.u_d, cmd.u_q, True, at=0.0, tag=cmd.counter)
                    break
                self.stale += 1
                continue
            if self.now() < deadline:
                continue
            if tries < self.max_resends:
                tries += 1
                self.resends += 1
                self._send(sample)
                deadline = self.now() + self.resend_timeout
                continue
            self.unanswered += 1
            break
        self._advance()
        return True


class RealtimeLoop(_Loop):
    """A fixed-rate monotonic deadline loop (module docstring)."""

    def __init__(self, inverter: Inverter, send: Send, receive: Receive,
                 now: Callable[[], float] = time.monotonic,
                 on_period: Callable[[InverterSample], None] | None = None,
                 on_idle: Callable[[], None] | None = None):
        super().__init__(inverter, send, receive, now, on_period)
        self.Ts = inverter.settings.Ts
        self.missed = 0                    # periods whose feedback could not be sent in time
        self.too_old = 0                   # enabling commands refused: answering a sample too old
        self.lateness: list[float] = []    # wake-up after each deadline [s]
        self.send_lateness: list[float] = []   # deadline -> its feedback sent [s]
        self._t_k = math.nan               # monotonic time of the current sample
        self._on_idle = on_idle

    def start(self) -> None:
        """Send sample 0 now; the deadline grid starts here."""
        self._t_k = self.now()
        self._send_sample()

    def period(self, should_stop: Callable[[], bool] = lambda: False) -> bool:
        """Serve commands until the next deadline, integrate, send the next sample."""
        deadline = self._t_k + self.Ts
        idle = self._on_idle
        while True:
            if should_stop():
                return False
            remaining = deadline - self.now()
            if remaining <= 0:
                break
            cmd = self._receive(remaining)
            if cmd is not None:
                self._latency(cmd)
                # answering an older sample than the one sent at t_k: it missed its latch
                age = (self.inverter.k - cmd.answers) % COUNTER_MODULO
                limit = self.inverter.settings.max_command_age
                if cmd.enable and limit and age > limit and not self.inverter.gates_on:
                    self.too_old += 1          # model/inverter.py, command age
                    continue
                late = age != 0
                self.inverter.command(cmd.u_d, cmd.u_q, cmd.enable, at=cmd.arrival - self._t_k,
                                      late=late, tag=cmd.counter)
                if idle is not None:
                    idle()                        # the next command is a sample away
                    idle = None
        late = self.now() - deadline
        self.lateness.append(late)
        due = 1 + int(late // self.Ts)          # > 1: whole periods slept through
        self.missed += due - 1
        for _ in range(due):
            self._advance()
        self._t_k += due * self.Ts
        self._send_sample()
        self.send_lateness.append(self.now() - self._t_k)
        return True
