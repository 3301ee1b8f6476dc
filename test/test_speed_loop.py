"""The ROS-free loop core (control/speed_loop.py) on the core's plant: typed samples in,
typed commands out, every decision the speed_controller node used to make itself."""
import math

import pytest

from pmsm_control.control.speed_controller_params import build_config
from pmsm_control.control.speed_loop import LAG_HOLD, SpeedLoop
from pmsm_control.drive_interface import NO_FAULT, DriveFeedback, DriveState, Fault
from pmsm_control.model.pmsm import PMSM

TS = 1e-3


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def make(**values):
    events = []
    clock = Clock()
    loop = SpeedLoop(build_config({'control_period': TS, **values}),
                     lambda level, text, key: events.append((level, text, key)), clock)
    return loop, events, clock


def feedback(seq, plant=None, state=DriveState.ENABLED, faults=NO_FAULT, **over):
    m = plant.measure() if plant is not None else None
    fb = DriveFeedback(seq, seq * TS, m.omega if m else 0.0, 0.0, m.i_d if m else 0.0,
                       m.i_q if m else 0.0, 311.0, state, faults)
    return fb._replace(**over)


def test_the_loop_holds_the_setpoint_on_the_plant():
    loop, _, clock = make()
    plant = PMSM()
    assert loop.set_setpoint(50.0)
    for k in range(3000):
        clock.t = k * TS
        cmd = loop.update(feedback(k, plant), k * TS)
        assert cmd.seq == k and cmd.enable and cmd.stamp == k * TS
        plant.step(cmd.u_d, cmd.u_q, 0.5, TS)
    assert plant.measure().omega == pytest.approx(50.0, abs=0.1)
    assert loop.count["samples"] == 3000 and loop.status() == "running"
    assert math.isfinite(loop.d1_hat)


def test_duplicates_reordered_gaps_and_a_restarted_source():
    loop, events, _ = make()
    assert loop.update(feedback(10), 0.0) is not None
    assert loop.update(feedback(10), 0.0) is None               # duplicate
    assert loop.update(feedback(8), 0.0) is None                # reordered
    assert loop.update(feedback(14), 0.0).seq == 14             # 3 lost
    assert loop.update(feedback(2), 0.0) is None                # within the window
    assert loop.update(feedback(14 - 101), 0.0) is not None     # far back: restarted
    c = loop.count
    assert (c['dropped_duplicate'], c['dropped_reordered'], c['seq_gaps'], c['seq_resets']) == \
        (1, 2, 3, 1)
    assert any('restarted' in text for _, text, _ in events)


def test_non_finite_measurement_is_answered_with_a_disable():
    loop, events, _ = make()
    cmd = loop.update(feedback(1, omega=math.nan), 0.0)
    assert cmd is not None and not cmd.enable and (cmd.u_d, cmd.u_q) == (0.0, 0.0)
    assert loop.count['bad_measurement'] == 1
    assert events[-1][0] == 'error' and events[-1][2] == 'bad_measurement'
    assert loop.update(feedback(2), 0.0).enable                 # restarts, runs


def test_a_drive_not_enabled_keeps_the_law_at_the_measurement():
    loop, _, _ = make()
    loop.set_setpoint(50.0)
    for k in range(50):
        cmd = loop.update(feedback(k, state=DriveState.FAULT, faults=Fault.OVERCURRENT), 0.0)
        # the answer enables at the voltage holding zero current (zero at rest): the
        # law runs from the next sample
        assert cmd.enable and (cmd.u_d, cmd.u_q) == (0.0, 0.0)
    # restarted every sample: no integrator wound up while no current could flow
    assert loop.count['drive_not_enabled'] == 50 and loop.status() == 'drive_not_enabled'
    assert loop.faults == Fault.OVERCURRENT
    assert loop.update(feedback(50, state=None), 0.0).enable    # no state known: not enabled
    assert loop.count['drive_not_enabled'] == 51


def test_a_spinning_rotor_is_caught_without_a_current_spike():
    """Enabling a drive on a turning rotor: the answer to a not-ENABLED sample is the
    back EMF (eq. (1) at i = 0), so the gates close on no current. Measured on the
    inverter model: zero voltage there is a short circuit that trips it."""
    from pmsm_control.model.inverter import ENABLED, Inverter, InverterSettings
    from pmsm_control.model.params import DriveLimits, MotorParams
    motor, limits = MotorParams(), DriveLimits()
    loop, _, _ = make()
    omega = 60.0
    cmd = loop.update(feedback(0, omega=omega, state=DriveState.DISABLED), 0.0)
    assert cmd.enable and cmd.u_d == 0.0
    assert cmd.u_q == pytest.approx(motor.n_p * omega * motor.Phi, rel=1e-12)
    # a back EMF beyond the voltage circle cannot be held: not enabled until it slows
    w_top = limits.u_max / (motor.n_p * motor.Phi)
    top = loop.update(feedback(1, omega=1.01 * w_top, state=DriveState.DISABLED), 0.0)
    assert not top.enable and (top.u_d, top.u_q) == (0.0, 0.0)
    assert loop.count['catch_refused'] == 1
    assert loop.update(feedback(2, omega=-0.99 * w_top, state=DriveState.DISABLED), 0.0).enable

    def enable_on_turning_rotor(first):
        inv = Inverter(motor, limits, InverterSettings())
        inv.reset(omega=omega)
        loop, _, _ = make()
        loop.set_setpoint(omega)
        peak = 0.0
        for k in range(100):
            s = inv.sample()
            cmd = loop.update(DriveFeedback(k, s.t, s.omega, s.theta, s.i_d, s.i_q,
                                            s.u_dc, s.state, s.faults), s.t)
            if k == 0 and first is not None:
                cmd = cmd._replace(u_d=first[0], u_q=first[1])
            inv.command(cmd.u_d, cmd.u_q, cmd.enable)
            inv.advance()
            peak = max(peak, math.hypot(inv.x[0], inv.x[1]))
        return inv, peak

    inv, peak = enable_on_turning_rotor(None)
    assert inv.state == ENABLED and inv.trips == 0 and peak < 0.5 * limits.i_trip
    shorted, _ = enable_on_turning_rotor((0.0, 0.0))      # the old answer: zero voltage
    assert shorted.trips >= 1


def test_a_drive_applying_commands_too_late_is_held_off():
    """max_command_lag: the drive's report of the command it applied lags the sample
    by more than the bound in 3 samples in a row -> enable=0 until 3 reports in a row
    are back within it (the disable answers report too); one late sample (a missed
    latch) is not enough to hold, one quick one not enough to end the hold; 0: off."""
    def run(limit, lags, state=DriveState.ENABLED):
        loop, events, _ = make(max_command_lag=limit)
        out = []
        for k, lag in enumerate(lags, start=100):
            fb = feedback(k, state=state, applied=k - 1 - lag)
            out.append(loop.update(fb, 0.0).enable)
        return out, loop, events
    out, loop, events = run(4, [1, 6, 1, 6, 6, 6, 6, 1, 1, 6, 1, 1, 1, 1])
    assert out == [True, True, True, True, True, False, False, False, False, False,
                   False, False, True, True]
    assert loop.count['lag_holds'] == 7
    assert any(key == 'lag_holds' for _, _, key in events)
    # gates off (no report, applied -1): held LAG_HOLD samples, then enabled to probe
    loop, _, _ = make(max_command_lag=4)
    got = [loop.update(feedback(k, applied=k - 7), 0.0).enable for k in range(100, 103)]
    assert got == [True, True, False]
    got = [loop.update(feedback(k, state=DriveState.DISABLED, applied=-1), 0.0).enable
           for k in range(103, 103 + LAG_HOLD + 1)]
    assert not any(got[:LAG_HOLD - 1]) and got[-1]
    out, _, _ = run(0, [1, 6, 6, 6, 6])                       # off
    assert out == [True] * 5
    # held off whatever the drive's state: a disabled drive is not re-enabled
    out, _, _ = run(4, [9, 9, 9, 9, 1, 1, 1], state=DriveState.DISABLED)
    assert out == [True, True, False, False, False, False, True]


def test_stale_state_disables_then_the_next_sample_restarts():
    loop, events, clock = make(state_timeout=0.02)
    assert loop.check_stale(0.0) is None                        # nothing received yet
    loop.update(feedback(1), 0.0)
    clock.t = 0.01
    assert loop.check_stale(0.0) is None
    clock.t = 0.05
    first, again = loop.check_stale(1.0), loop.check_stale(2.0)
    assert not first.enable and first.seq == 1 and again.stamp == 2.0
    assert loop.count['stale_faults'] == 1 and loop.status() == 'stale'
    # after a stale period any seq is taken (the source may have restarted)
    assert loop.update(feedback(1), 0.0) is not None and loop.status() == 'running'


def test_setpoints_rejected_and_clamped_and_reclamped_on_a_new_limit():
    loop, _, _ = make(speed_limit=100.0)
    assert not loop.set_setpoint(math.inf) and loop.count['setpoints_rejected'] == 1
    loop.set_setpoint(-150.0)
    assert loop.setpoint == -100.0 and loop.count['setpoints_clamped'] == 1
    loop.reconfigure(build_config({'control_period': TS, 'speed_limit': 120.0}))
    assert loop.setpoint == -120.0 and loop.count['setpoints_clamped'] == 1


def test_a_new_law_is_taken_at_the_next_sample():
    loop, _, _ = make()
    loop.update(feedback(0), 0.0)
    old = loop.law.controller
    config = build_config({'control_period': TS, 'controller': 'pi'})
    loop.reconfigure(config, loop.build_law(config))
    assert loop.law.pending and loop.law.controller is old
    loop.update(feedback(1), 0.0)
    assert loop.law.controller is not old and type(loop.law.controller).name == 'pi'
