"""The simulated inverter (model/inverter.py) and its clocks (model/sim_loop.py)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from pmsm_control.config_errors import ConfigError
from pmsm_control.model.inverter import (COMMAND_TIMEOUT, DISABLED, ENABLED, FAULT,
                                         OVERCURRENT, Inverter, InverterSettings,
                                         coast_step, pack_coast)
from pmsm_control.model.params import DriveLimits, MotorParams
from pmsm_control.model.pmsm import pack_plant, pmsm_step
from pmsm_control.model.sim_loop import LockstepLoop, RealtimeLoop, ReceivedCommand

MOTOR, LIMITS = MotorParams(), DriveLimits()
TS = 1e-3


def make(**kw) -> Inverter:
    return Inverter(MOTOR, LIMITS, InverterSettings(**kw))


def run_enabled(inv: Inverter, u_d: float, u_q: float, periods: int) -> None:
    for _ in range(periods):
        inv.command(u_d, u_q, True)
        inv.advance()


# -- plant stepping ---------------------------------------------------------------------
def test_command_at_sample_holds_over_period_like_the_offline_plant():
    inv = make(i_trip=1e3)
    inv.load_torque = 0.5
    x = np.zeros(4)
    p = pack_plant(MOTOR, LIMITS)
    for k in range(50):
        u = (-3.0, 40.0 + k)
        inv.command(*u, True)
        inv.advance()
        pmsm_step(x, p, u[0], u[1], 0.5, TS)       # the offline simulator's one call
        assert inv.k == k + 1
    np.testing.assert_allclose(inv.x, x, rtol=1e-12, atol=1e-12)
    assert inv.x[2] > 0.0                            # it did accelerate


def test_late_command_takes_effect_at_next_pwm_update():
    inv = make(i_trip=1e3)
    run_enabled(inv, 0.0, 30.0, 5)
    x = inv.x.copy()
    inv.command(0.0, 60.0, True, at=0.35e-3)        # -> PWM update at 0.4 ms
    inv.advance()
    p = pack_plant(MOTOR, LIMITS)
    pmsm_step(x, p, 0.0, 30.0, 0.0, 0.4e-3)
    pmsm_step(x, p, 0.0, 60.0, 0.0, 0.6e-3)
    np.testing.assert_allclose(inv.x, x, rtol=1e-10, atol=1e-12)


def test_command_after_last_pwm_update_applies_from_next_period():
    inv = make(i_trip=1e3)
    run_enabled(inv, 0.0, 30.0, 3)
    inv.command(0.0, 90.0, True, at=0.95e-3)        # after the update at 0.9 ms
    before = inv.x.copy()
    inv.advance()
    assert inv.u == (0.0, 30.0)                      # the whole period on the old command
    ref = before.copy()
    pmsm_step(ref, pack_plant(MOTOR, LIMITS), 0.0, 30.0, 0.0, TS)
    np.testing.assert_allclose(inv.x, ref, rtol=1e-10, atol=1e-12)
    inv.advance()                                    # no new command: it applies now
    assert inv.u == (0.0, 90.0) and inv.state == ENABLED


def test_plant_variation_changes_the_true_plant_only():
    a, b = make(i_trip=1e3), make(i_trip=1e3)
    b.set_motor(MOTOR.scaled(Phi=1.3))
    run_enabled(a, 0.0, 50.0, 20)
    run_enabled(b, 0.0, 50.0, 20)
    assert b.x[1] != pytest.approx(a.x[1], rel=1e-3)   # more back-EMF, other current


# -- watchdog --------------------------------------------------------------------------
def test_disabled_drive_needs_no_commands():
    inv = make(watchdog_timeout=3e-3)
    for _ in range(20):
        inv.advance()
    assert inv.state == DISABLED and not inv.faults


def test_watchdog_turns_power_stage_off_currents_decay_speed_coasts():
    inv = make(watchdog_timeout=3e-3, i_trip=1e3)
    inv.load_torque = 2.0
    run_enabled(inv, 0.0, 60.0, 300)
    assert inv.state == ENABLED and abs(inv.x[1]) > 1.0
    speeds = []
    # the last command came at t_299; at t_302 it is 3 ms old: still within the timeout
    for _ in range(2):
        inv.advance()
    assert inv.state == ENABLED
    inv.advance()                                    # at t_303 it is 4 ms old
    assert inv.state == FAULT and inv.faults == COMMAND_TIMEOUT
    for _ in range(5):
        inv.advance()
        speeds.append(inv.x[2])
    assert inv.x[0] == 0.0 and inv.x[1] == 0.0      # gates off: no current left
    assert 0.0 < speeds[-1] < speeds[0]              # coasting down under T_L and friction
    decel = (speeds[0] - speeds[-1]) / 4e-3
    assert decel == pytest.approx((2.0 + MOTOR.B * speeds[0]) / MOTOR.J, rel=0.01)


def test_latched_fault_needs_disable_then_enable():
    inv = make(watchdog_timeout=2e-3)
    run_enabled(inv, 0.0, 20.0, 5)
    for _ in range(4):
        inv.advance()
    assert inv.state == FAULT
    run_enabled(inv, 0.0, 20.0, 3)                   # enable alone does not clear
    assert inv.state == FAULT and inv.x[1] == 0.0
    inv.command(0.0, 0.0, False)
    inv.advance()
    assert inv.state == FAULT                        # acknowledged, still off
    inv.command(0.0, 20.0, True)
    inv.advance()
    assert inv.state == ENABLED and not inv.faults and inv.x[1] != 0.0


# -- current trip ----------------------------------------------------------------------
def test_overcurrent_trips_and_latches():
    inv = make(i_trip=5.0)
    inv.command(0.0, 150.0, True)                    # standstill: ~45 A/ms into 3.3 mH
    inv.advance()
    assert inv.state == FAULT and inv.faults == OVERCURRENT
    # gates off at the first PWM piece above 5 A: the current never got far past it
    assert math.hypot(inv.x[0], inv.x[1]) < 5.0
    inv.command(0.0, 150.0, True)
    inv.advance()
    assert inv.state == FAULT
    assert inv.sample().state == FAULT and OVERCURRENT in inv.sample().faults


def test_coast_currents_reach_zero_in_L_i_over_umax():
    q = pack_coast(MOTOR, LIMITS)
    x = np.array([0.0, 10.0, 50.0, 1.0])
    t_zero = MOTOR.L_q * 10.0 / LIMITS.u_max          # ~0.19 ms
    coast_step(x, q, 0.0, 0.5 * t_zero)
    assert x[1] == pytest.approx(5.0, rel=1e-9)
    coast_step(x, q, 0.0, t_zero)
    assert x[1] == 0.0


def test_coast_mechanics_match_eq_2_without_current():
    q = pack_coast(MOTOR, LIMITS)
    x = np.array([0.0, 0.0, 50.0, 0.0])
    T_L, h, n = 1.0, 1e-4, 1000
    for _ in range(n):
        coast_step(x, q, T_L, h)
    tau = MOTOR.J / MOTOR.B
    w_inf = -T_L / MOTOR.B
    exact = w_inf + (50.0 - w_inf) * math.exp(-n * h / tau)
    assert x[2] == pytest.approx(exact, rel=1e-6)


@pytest.mark.parametrize('kw, key', [
    ({'pwm_period': 3e-4}, 'pwm_period'),
    ({'watchdog_timeout': 5e-4}, 'watchdog_timeout'),
    ({'i_trip': -1.0}, 'i_trip'),
    ({'Ts': 0.0}, 'control_period'),
])
def test_bad_settings_name_the_key(kw, key):
    with pytest.raises(ConfigError) as err:
        make(**kw)
    assert err.value.key == key


# -- lockstep --------------------------------------------------------------------------
class Bus:
    """A test double for the CAN side: records samples, plays scripted answers."""

    def __init__(self, answer=True):
        self.sent = []
        self.queue = []
        self.answer = answer
        self.t = 0.0

    def now(self):
        return self.t

    def send(self, sample):
        self.sent.append(sample)
        if self.answer:
            self.queue.append(ReceivedCommand(sample.k % 256, 0.0, 8.0, True, self.t))

    def receive(self, timeout):
        if self.queue:
            return self.queue.pop(0)
        self.t += timeout
        return None


def test_lockstep_advances_one_period_per_answer():
    bus = Bus()
    inv = make()
    loop = LockstepLoop(inv, bus.send, bus.receive, now=bus.now)
    for _ in range(10):
        assert loop.period()
    assert inv.k == 10 and [s.k for s in bus.sent] == list(range(10))
    assert loop.resends == 0 and loop.unanswered == 0 and inv.state == ENABLED


def test_lockstep_ignores_stale_answers_but_not_a_disable():
    bus = Bus(answer=False)
    inv = make()
    loop = LockstepLoop(inv, bus.send, bus.receive, now=bus.now)
    bus.queue = [ReceivedCommand(0, 0.0, 8.0, True, 0.0)]
    loop.period()                                    # k = 0 answered
    bus.queue = [ReceivedCommand(0, 0.0, 9.0, True, 0.0),      # answers the old sample
                 ReceivedCommand(7, 0.0, 0.0, False, 0.0),      # a bridge's disable frame
                 ReceivedCommand(1, 0.0, 8.0, True, 0.0)]
    loop.period()
    assert loop.stale == 1 and inv.k == 2
    assert inv.state == ENABLED and inv.u == (0.0, 8.0)   # disable, then enable again


def test_lockstep_disable_answering_the_sample_is_its_answer():
    """A bridge holding the drive answers each sample with a disable: the period runs
    with the gates off, and the loop keeps its pace (no resends); a disable for another
    sample (the bridge's watchdog: the sample answered last) acts but answers nothing."""
    bus = Bus(answer=False)
    inv = make()
    loop = LockstepLoop(inv, bus.send, bus.receive, now=bus.now)
    bus.queue = [ReceivedCommand(0, 0.0, 8.0, True, 0.0)]    # the controller's answer
    loop.period()
    assert inv.k == 1 and inv.state == ENABLED and inv.u == (0.0, 8.0)
    bus.queue = [ReceivedCommand(0, 0.0, 0.0, False, 0.0),   # watchdog frame: answered 0
                 ReceivedCommand(1, 0.0, 8.0, True, 0.0)]
    loop.period()
    assert inv.k == 2 and loop.resends == 0 and inv.state == ENABLED and inv.u == (0.0, 8.0)
    bus.queue = [ReceivedCommand(2, 0.0, 0.0, False, 0.0)]   # held: a disable answering 2
    loop.period()
    assert inv.k == 3 and loop.resends == 0 and loop.unanswered == 0
    assert inv.state == DISABLED


def test_lockstep_resends_a_lost_sample_then_goes_on_without_answer():
    bus = Bus(answer=False)
    inv = make()
    loop = LockstepLoop(inv, bus.send, bus.receive, resend_timeout=0.05, max_resends=3,
                        now=bus.now)
    loop.period()
    assert [s.k for s in bus.sent] == [0, 0, 0, 0]   # first send + 3 resends
    assert loop.resends == 3 and loop.unanswered == 1 and inv.k == 1


def test_lockstep_stops_when_asked():
    bus = Bus(answer=False)
    loop = LockstepLoop(make(), bus.send, bus.receive, now=bus.now)
    assert loop.period(should_stop=lambda: True) is False


# -- real time -------------------------------------------------------------------------
def test_realtime_applies_commands_with_their_arrival_offset_and_counts_overruns():
    bus = Bus(answer=False)
    inv = make()
    loop = RealtimeLoop(inv, bus.send, bus.receive, now=bus.now)
    loop.start()
    bus.queue = [ReceivedCommand(0, 0.0, 8.0, True, 0.25e-3)]
    bus.t = 0.25e-3
    loop.period()                                    # command at 0.25 ms -> from 0.3 ms
    assert inv.k == 1 and loop.missed == 0 and inv.state == ENABLED
    assert loop.latencies == [pytest.approx(0.25e-3)]
    ref = np.zeros(4)
    p = pack_plant(MOTOR, LIMITS)
    pmsm_step(ref, p, 0.0, 0.0, 0.0, 0.3e-3)
    pmsm_step(ref, p, 0.0, 8.0, 0.0, 0.7e-3)
    np.testing.assert_allclose(inv.x, ref, rtol=1e-10, atol=1e-12)
    bus.t += 2.5e-3             # descheduled: wakes 1.5 ms after the deadline at 2 ms
    loop.period()
    assert loop.missed == 1 and inv.k == 3 and bus.sent[-1].k == 3


def test_realtime_idle_slot_runs_once_after_the_periods_first_command():
    """on_idle (motor_sim's true-state batches): once per period, where it delays
    nothing: right after the period's first command, late or not; a period without
    one has none; never between the deadline and the feedback."""
    bus = Bus(answer=False)
    inv = make()
    when = []
    loop = RealtimeLoop(inv, bus.send, bus.receive, now=bus.now,
                        on_idle=lambda: when.append((bus.t, inv.k, len(bus.sent))))
    loop.start()
    bus.queue = [ReceivedCommand(0, 0.0, 8.0, True, 0.2e-3)]
    bus.t = 0.2e-3
    loop.period()                                    # answered at 0.2 ms: idle then
    assert when == [(pytest.approx(0.2e-3), 0, 1)]
    loop.period()                                    # no command: no idle slot
    assert len(when) == 1
    bus.queue = [ReceivedCommand(1, 0.0, 8.0, True, 2.0e-3),   # late: answers sample 1
                 ReceivedCommand(2, 0.0, 8.0, True, 2.0e-3)]
    loop.period()
    assert len(when) == 2 and when[1] == (pytest.approx(2.0e-3), 2, 3)   # once
    assert loop.send_lateness == [pytest.approx(0.0)] * 3 and loop.missed == 0


def test_load_interlock_lets_go_of_a_coasting_rotor():
    """load_interlock: T_L acts only while ENABLED; off (default) it also drives the
    rotor with the gates off, as an active load does."""
    def coast(interlock):
        inv = make()
        inv.load_interlock = interlock
        inv.load_torque = -5.0                 # drives the rotor forward
        run_enabled(inv, 0.0, 0.0, 3)
        w_on = inv.x[2]
        inv.command(0.0, 0.0, False)
        for _ in range(20):
            inv.advance()
        return inv, w_on
    held, w_on = coast(True)
    assert w_on > 0.0 and held.state == DISABLED and held.load_applied == 0.0
    assert held.x[2] <= w_on                   # only friction acts: it slows
    free, w_on = coast(False)
    assert free.load_applied == -5.0 and free.x[2] > w_on + 20 * 1e-3 * 5.0 / MOTOR.J / 2


def test_warm_up_leaves_the_state_untouched():
    inv = make()
    inv.command(1.0, 5.0, True)
    inv.advance()
    before = (inv.x.copy(), inv.k, inv.state, inv.u, list(inv._pending), inv.commands)
    inv.warm_up()
    assert np.array_equal(inv.x, before[0])
    assert (inv.k, inv.state, inv.u, inv._pending, inv.commands) == before[1:]


def test_next_period_latch_delays_every_enabling_command_by_one_period():
    """apply_at='next_period': the command of sample k acts over [t_k+1, t_k+2),
    wherever in period k it arrived; a disable still acts at the next PWM update."""
    late = make(apply_at='next_period')
    ref = make()
    for inv in (late, ref):
        inv.command(0.0, 0.0, True)
        inv.advance()                          # both enabled, zero voltage
    late.command(0.0, 20.0, True, at=0.0)      # arrives at the sample itself
    ref.command(0.0, 20.0, True, at=0.0)
    late.advance()
    ref.advance()
    assert late.u_applied == (0.0, 0.0) and ref.u_applied[1] > 0.0
    before = late.x.copy()
    late.command(0.0, 20.0, True, at=0.0)     # the next answer, same voltage
    late.advance()                            # now the first command acts
    assert late.u_applied[1] > 0.0 and late.x[1] > before[1]
    late.command(0.0, 0.0, False, at=0.35e-3)  # a disable: at the next PWM update
    late.advance()
    assert late.state == DISABLED


def test_apply_at_is_validated():
    with pytest.raises(ConfigError, match='apply_at'):
        make(apply_at='later')


def test_next_period_command_that_missed_its_latch_acts_at_the_next_pwm_update():
    inv = make(apply_at='next_period')
    inv.command(0.0, 0.0, True)
    inv.advance()
    inv.advance()                               # enabled, zero voltage
    inv.command(0.0, 20.0, True, at=0.35e-3, late=True)
    inv.advance()
    assert inv.u_applied[1] > 0.0               # within this period (from 0.4 ms)
    on_time = make(apply_at='next_period')
    on_time.command(0.0, 0.0, True)
    on_time.advance()
    on_time.advance()
    on_time.command(0.0, 20.0, True, at=0.35e-3)
    on_time.advance()
    assert on_time.u_applied == (0.0, 0.0)      # the next period


def test_realtime_loop_marks_an_answer_to_an_older_sample_late():
    inv = make(apply_at='next_period')
    got = []
    orig = inv.command
    inv.command = lambda *a, **kw: (got.append(kw.get('late')), orig(*a, **kw))[1]
    t = [0.0]
    queue = []

    def receive(timeout):
        if queue:
            return queue.pop(0)
        t[0] += timeout                            # nothing came: the wait ran out
        return None
    loop = RealtimeLoop(inv, lambda s: None, receive, now=lambda: t[0])
    loop.start()                                   # sample 0 sent
    loop.period()                                  # period 0 -> sample 1 sent
    queue.append(ReceivedCommand(1, 0.0, 5.0, True, t[0]))   # answers sample 1: on time
    queue.append(ReceivedCommand(0, 0.0, 5.0, True, t[0]))   # answers sample 0: late
    loop.period()
    assert got == [False, True]


def test_realtime_loop_refuses_an_enable_answering_a_sample_too_old():
    """max_command_age: an enable answering a sample more than that many periods old
    does not turn the gates on (and does not feed the watchdog); with the gates on a
    late command is taken; a disable that old acts; 0 turns the check off."""
    def run(max_age, behind, on_time=0, enable=True, periods=20):
        # on time for ``on_time`` periods, then every answer ``behind`` periods old
        inv = make(max_command_age=max_age, watchdog_timeout=5e-3)
        t = [0.0]
        queue = []

        def receive(timeout):
            if queue:
                return queue.pop(0)
            t[0] += timeout
            return None
        loop = RealtimeLoop(inv, lambda s: None, receive, now=lambda: t[0])
        loop.start()
        for _ in range(periods):
            k = inv.k
            lag = 0 if k < on_time else behind
            if k >= lag:
                queue.append(ReceivedCommand(k - lag, 0.0, 5.0, enable or k < on_time, t[0]))
            loop.period()
        return inv, loop

    inv, loop = run(4, 4)                          # 4 periods old: enables
    assert loop.too_old == 0 and inv.state == ENABLED
    inv, loop = run(4, 5)                          # 5: the gates stay off
    assert loop.too_old == 15 and inv.commands == 0 and inv.state == DISABLED
    inv, loop = run(4, 5, on_time=5)               # enabled on time, then late: taken
    assert loop.too_old == 0 and inv.state == ENABLED and inv.commands == 20
    inv, loop = run(0, 5)                          # the check off
    assert loop.too_old == 0 and inv.state == ENABLED
    inv, loop = run(4, 5, on_time=5, enable=False)  # a disable is never refused
    assert loop.too_old == 0 and inv.commands == 20 and inv.state == DISABLED
