"""drive_can.link.DriveLink without ROS, on python-can's in-process virtual bus.

The process tests (test_drive_bridge.py) cover the bridge end to end on a remote
bus; these cover what a remote bus cannot produce (error frames, bus-off, a second
controller on the bus, inverter faults) and the command checks, quickly.
"""
from __future__ import annotations

import itertools
import time
import math

import can
import pytest

from conftest import wait_for
from pmsm_control.drive_can import bus as canbus
from pmsm_control.drive_can.link import ERROR, OK, WARN, DriveLink, LinkConfig
from pmsm_control.drive_can.protocol import DriveProtocol
from pmsm_control.drive_interface import DriveState

DISABLED, ENABLED, FAULT = DriveState.DISABLED, DriveState.ENABLED, DriveState.FAULT

proto = DriveProtocol()
_channels = itertools.count()


class ManualClock:
    """An injected clock for the link's watchdogs: time moves only when a test says so."""

    def __init__(self):
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def make_link(clock=None):
    channel = f'h5-link-{next(_channels)}'
    samples = []
    kw = {} if clock is None else {'clock': clock}
    link = DriveLink(LinkConfig(interface='virtual', channel=channel, command_timeout=0.05,
                                feedback_timeout=0.5, reconnect_backoff_min=0.01),
                     proto, lambda *a: samples.append(a), **kw)
    inverter = canbus.open_bus('virtual', channel)
    link.start()
    return link, inverter, samples


@pytest.fixture
def setup():
    link, inverter, samples = make_link()
    yield link, inverter, samples
    link.stop()
    canbus.close_bus(inverter)


@pytest.fixture
def manual():
    """The link on a ManualClock (its watchdog thread runs, but sees only that time)."""
    clock = ManualClock()
    link, inverter, samples = make_link(clock)
    yield link, inverter, samples, clock
    link.stop()
    canbus.close_bus(inverter)


def send(bus, frame):
    bus.send(canbus.to_message(frame))


def feed(bus, k, status=True):
    if status:
        send(bus, proto.encode_status(k % 256, ENABLED, 0, 300.0))
    for f in proto.encode_sample(k % 256, 1.0 + k, 0.5, 0.0, 0.1):
        send(bus, f)


def took_the_disable(bus, k):
    """The drive reports the disable frames it got (DISABLED): after a watchdog hold
    the bridge forwards enabling commands only then (docs/drive_bridge.md)."""
    send(bus, proto.encode_status(k % 256, DISABLED, 0, 300.0))


def commands(bus, timeout=0.5):
    out = []
    while (msg := bus.recv(timeout)) is not None:
        if msg.arbitration_id == proto.command_id:
            out.append(proto.decode(msg.arbitration_id, msg.data))
        timeout = 0.02     # below the watchdog's 50 ms between its disable frames
    return out


def test_samples_commands_and_their_checks(setup):
    link, inv, samples = setup
    feed(inv, 0)
    wait_for(lambda: samples, 5, what='first sample')
    seq, sample, status, _ = samples[0]
    assert (seq, sample.omega, status.u_dc) == (0, 1.0, 300.0)
    assert link.command(0, 1.0, 2.0, True) == 'seq 0: bridge not active'
    link.set_forwarding(True)
    assert link.command(0, 1.0, 2.0, True) is None
    assert link.command(0, 1.0, 2.0, True).startswith('seq 0 already answered')
    assert link.command(5, 1.0, 2.0, True).startswith('seq 5 answers no published sample')
    assert link.command(0.5, 1.0, 2.0, True).startswith('seq 0.5 is not an integer')
    feed(inv, 1)
    wait_for(lambda: len(samples) == 2, 5, what='second sample')
    assert 'not finite' in link.command(1, math.nan, 0.0, True)
    assert link.command(1, 400.0, 0.0, True) is None          # clamped, counted
    assert link.counters['commands_saturated'] == 1
    sent = commands(inv)
    got = [c for c in sent if c.enable]
    assert [(c.answers, c.u_d, c.u_q) for c in got] == [(0, 1.0, 2.0), (1, 327.67, 0.0)]
    # the inverter's applied report maps back to the seq its command answered; the
    # bridge's own disable frame, a counter never sent and one that cannot have acted
    # yet map to none (-1)
    assert link.applied_seq(got[0].counter, 2) == 0 and link.applied_seq(got[1].counter, 2) == 1
    off = [c.counter for c in sent if not c.enable]
    assert off and link.applied_seq(off[0], 2) == -1
    assert link.applied_seq(200, 2) == -1 and link.applied_seq(got[1].counter, 1) == -1
    assert link.applied_seq(got[0].counter, 2 + 128) == -1      # another counter epoch
    assert link.latency_percentiles() is not None


def test_a_disable_that_answers_a_sample_maps_back_to_it(setup):
    """The controller's enable=0 answer is a command for its sample like any other: the
    inverter's applied report of it maps back to that seq (the controller watches the
    link's lag with the gates off, speed_loop.py), where the bridge's own disable does
    not; so do the disable frames answering the controller while the bridge holds."""
    link, inv, samples = setup
    link.set_forwarding(True)
    for k in range(3):
        feed(inv, k)
    wait_for(lambda: len(samples) == 3, 5, what='three samples')
    assert link.command(0, 0.0, 0.0, False) is None
    link.disable()                                   # held: answered with disable frames
    assert link.command(1, 1.0, 2.0, True) is None
    sent = commands(inv)
    # the controller's disable for seq 0, the bridge's own (~/disable), the held answer
    # to seq 1
    assert [(c.enable, link.applied_seq(c.counter, 2)) for c in sent] == \
        [(False, 0), (False, -1), (False, 1)], sent


def test_command_timeout_holds_the_drive_disabled_and_reports_warn(manual):
    """On the injected clock: command_timeout 50 ms passes, feedback_timeout 500 ms does
    not, whatever the machine's load (on the wall clock, a stalled test could see the
    feedback fault, ERROR, instead of the command timeout, WARN)."""
    link, inv, samples, clock = manual
    feed(inv, 0)
    wait_for(lambda: samples, 5, what='first sample')
    link.set_forwarding(True)
    commands(inv)                                    # the start-up disable frames
    clock.t += 0.04                                  # < command_timeout: still running
    link.check_watchdogs()
    assert not link.command_timed_out and link.health() == (OK, 'running, drive ENABLED')
    clock.t += 0.02                                  # 60 ms without a command
    link.check_watchdogs()
    assert link.command_timed_out and link.health()[0] == WARN
    assert 'command timeout' in link.health()[1]
    first = [c for c in commands(inv) if not c.enable]
    assert first and all(c.u_d == c.u_q == 0.0 for c in first)
    clock.t += 0.06                                  # past one more command_timeout: again
    link.check_watchdogs()
    again = [c for c in commands(inv) if not c.enable]
    assert again and all(c.u_d == c.u_q == 0.0 for c in again)
    assert link.health()[0] == WARN and not link.feedback_timed_out


def test_error_frames_and_bus_off_reopen_the_bus(setup):
    link, inv, _ = setup
    inv.send(can.Message(arbitration_id=0x020, is_error_frame=True))          # no ACK
    wait_for(lambda: link.counters['error_frames'] == 1, 5, what='error frame')
    assert 'no ACK' in link.last_error and link.counters['bus_failures'] == 0
    inv.send(can.Message(arbitration_id=0x040, is_error_frame=True))          # bus-off
    wait_for(lambda: link.counters['bus_reopens'] == 1, 5, what='bus reopened')
    assert link.counters['bus_failures'] == 1 and link.last_error == 'bus-off'
    assert link.bus_open


def test_foreign_commands_inverter_fault_and_stale_status(setup):
    link, inv, samples = setup
    feed(inv, 10)
    wait_for(lambda: samples, 5, what='first sample')
    link.set_forwarding(True)
    # seq is the unwrapped inverter counter: the first sample 10 has seq 10.
    assert samples[0][0] == 10
    link.command(10, 0.0, 0.0, True)
    assert [c.answers for c in commands(inv) if c.enable] == [10]
    assert link.health() == (OK, 'running, drive ENABLED')
    send(inv, proto.encode_status(5, ENABLED, 0, 300.0))      # goes back: stale
    wait_for(lambda: link.counters['stale_counter'] == 1, 5, what='stale status')
    send(inv, proto.encode_status(11, FAULT, 0b1, 300.0))
    wait_for(lambda: link.health()[0] == ERROR, 5, what='fault')
    assert link.health()[1] == 'drive FAULT: overcurrent; held disabled until ~/clear_faults'
    send(inv, proto.encode_status(12, ENABLED, 0, 300.0))
    wait_for(lambda: link.status.counter == 12, 5, what='the ENABLED status taken')
    assert link.health()[0] == ERROR            # latched at the bridge: not by the drive alone
    assert link.clear_faults()[0]
    send(inv, proto.encode_command(0, 0, 1.0, 1.0, True))      # a second controller
    wait_for(lambda: link.counters['foreign_commands'] == 1, 5, what='foreign command')
    link.command(10, 0.0, 0.0, True)
    assert link.health()[0] == WARN


def test_feedback_timeout_is_an_error_and_recovers(setup):
    link, inv, samples = setup
    feed(inv, 0)
    wait_for(lambda: samples, 5, what='first sample')
    wait_for(lambda: link.feedback_timed_out, 5, what='feedback timeout')
    assert link.health()[0] == ERROR and 'feedback timeout' in link.health()[1]
    feed(inv, 200, status=False)                     # counter jumped: a new epoch, accepted
    wait_for(lambda: not link.feedback_timed_out, 5, what='recovery')
    assert samples[-1][0] > samples[0][0]            # seq keeps increasing


def test_resend_after_feedback_timeout_keeps_seq_and_answers(setup):
    """Lockstep motor_sim resends an unanswered sample with the same counter; after a
    feedback timeout the bridge once counted it as a new sample (seq + 1), so every
    later seq, and answers derived from it, was one off."""
    link, inv, samples = setup
    for k in (254, 255):
        feed(inv, k)
    wait_for(lambda: len(samples) == 2, 5, what='two samples')
    assert [s[0] for s in samples] == [254, 255]
    wait_for(lambda: link.feedback_timed_out, 5, what='feedback timeout')
    took_the_disable(inv, 255)
    feed(inv, 255)                                   # the resend of the last sample
    wait_for(lambda: len(samples) == 3, 5, what='the resend')
    assert samples[2][0] == 255 and samples[2][1].counter == 255   # same seq again
    assert not link.feedback_timed_out and link.counters['resent_samples'] == 1
    link.set_forwarding(True)
    assert link.command(255, 1.0, 0.0, True) is None
    for k in (256, 257):                             # then new samples, across the wrap
        feed(inv, k)
        wait_for(lambda: samples[-1][0] == k, 5, what=f'sample {k}')
        assert link.command(k, 1.0, 0.0, True) is None
    assert [s[0] for s in samples] == [254, 255, 255, 256, 257]
    got = [c.answers for c in commands(inv) if c.enable]
    assert got == [255, 0, 1] == [s % 256 for s in (255, 256, 257)]
    assert link.counters['lost_samples'] == 0


def test_new_epoch_after_feedback_timeout_keeps_seq_congruent(setup):
    link, inv, samples = setup
    feed(inv, 3)
    wait_for(lambda: samples, 5, what='first sample')
    wait_for(lambda: link.feedback_timed_out, 5, what='feedback timeout')
    took_the_disable(inv, 9)
    feed(inv, 9)                                     # samples 4..8 never came
    wait_for(lambda: len(samples) == 2, 5, what='sample after the timeout')
    assert samples[1][0] == 9 and link.counters['lost_samples'] == 5
    link.set_forwarding(True)
    assert link.command(9, 0.0, 0.0, True) is None
    assert [c.answers for c in commands(inv) if c.enable] == [9]


def test_unopenable_bus_is_reported_and_retried():
    link = DriveLink(LinkConfig(interface='remote', channel='ws://127.0.0.1:9/',
                                reconnect_backoff_min=0.01, reconnect_backoff_max=0.05),
                     proto, lambda *a: None)
    link.start()
    try:
        assert not link.bus_open
        level, text = link.health()
        assert level == ERROR and text.startswith('CAN bus down: cannot open CAN bus')
        n = link.counters['tx_dropped_bus_down']      # the watchdog's own tries count too
        assert not link.send_disable() and link.counters['tx_dropped_bus_down'] >= n + 1
    finally:
        link.stop()
    with pytest.raises(canbus.BusOpenError, match='unknown python-can interface'):
        DriveLink(LinkConfig(interface='nosuch'), proto, lambda *a: None)


def test_held_drive_answers_each_sample_with_a_disable_and_faults_latch(manual):
    """disable(): every command becomes a disable frame answering the same sample; the
    watchdog's own disables answer the sample answered last. A FAULT status latches
    until clear_faults(), which refuses while current flows with the gates off. On the
    injected clock: the watchdogs fire when the test moves the time, not when the
    machine stalls it."""
    link, inv, samples, clock = manual
    feed(inv, 0)
    wait_for(lambda: samples, 5, what='first sample')
    link.set_forwarding(True)
    commands(inv, 0.1)
    assert link.disable() == (True, 'disabled: the drive is held disabled until ~/enable')
    got = commands(inv, 0.1)
    assert [(c.enable, c.answers) for c in got] == [(False, 255)]   # nothing answered yet
    for k in (1, 2, 3):
        feed(inv, k)
        wait_for(lambda: len(samples) == k + 1, 5, what=f'sample {k}')
        assert link.command(k, 1.0, 2.0, True) is None
    got = commands(inv, 0.2)        # the held answers
    assert not [c for c in got if c.enable] and {1, 2, 3} <= {c.answers for c in got}
    clock.t += 0.06                 # > command_timeout: the watchdog's own disables
    link.check_watchdogs()
    got = commands(inv, 0.1)
    assert got and all(not c.enable and c.answers == 3 for c in got), got
    assert link.counters['commands_held'] == 3 and link.health()[0] == WARN
    ok, why = link.enable()
    assert ok and link.command(3, 1.0, 2.0, True).startswith('seq 3 already answered')
    feed(inv, 4)
    wait_for(lambda: len(samples) == 5, 5, what='sample 4')
    # the held answers and the watchdog's disables acted; reported again until the
    # bridge has seen it after its latest watchdog hold (a loaded machine may add one)
    deadline = time.monotonic() + 10.0
    while link.held and time.monotonic() < deadline:
        took_the_disable(inv, 4)
        time.sleep(0.02)
    assert not link.held
    assert link.command(4, 1.0, 2.0, True) is None
    assert [(c.enable, c.answers) for c in commands(inv, 0.1) if c.enable] == [(True, 4)]
    # overcurrent reported, 20 A still flowing: latched, enable refused, clear refused
    send(inv, proto.encode_status(5, FAULT, 0b1, 300.0))
    for f in proto.encode_sample(5, 1.0, 0.5, 0.0, 20.0):
        send(inv, f)
    wait_for(lambda: len(samples) == 6, 5, what='sample 5')
    assert link.fault_latched is not None and link.counters['faults_latched'] == 1
    ok, why = link.enable()
    assert not ok and 'clear_faults' in why
    ok, why = link.clear_faults()
    assert not ok and 'overcurrent: |i_dq| = 20.00 A' in why
    assert link.command(5, 1.0, 2.0, True) is None           # held: answered disabled
    assert not [c for c in commands(inv, 0.1) if c.enable]
    feed(inv, 6)                                              # the current is gone
    wait_for(lambda: len(samples) == 7, 5, what='sample 6')
    send(inv, proto.encode_status(6, FAULT, 0b1, 300.0))      # still FAULT until the edge
    ok, why = link.clear_faults()
    assert ok and 'overcurrent cleared' in why
    assert link.command(6, 1.0, 2.0, True) is None            # the 1 of the 0 -> 1 edge
    assert [c.enable for c in commands(inv, 0.1)][-1] is True
    feed(inv, 7)                                              # (status FAULT taken at 6: old)
    wait_for(lambda: len(samples) == 8, 5, what='sample 7')
    assert link.fault_latched is None
    clock.t += 0.06                                           # > command_timeout after it
    send(inv, proto.encode_status(8, FAULT, 0b1, 300.0))      # taken after the edge: new
    wait_for(lambda: link.fault_latched is not None, 5, what='the fault latched again')
    assert link.counters['faults_latched'] == 2


def test_a_clear_overtaken_by_a_hold_latches_the_fault_again(manual):
    """~/clear_faults, then a command timeout before any enabling command carried the
    clear to the drive: the drive, still in FAULT, never reports the DISABLED the
    bridge now waits for; the FAULT latches again (reported, and cleared by a new
    ~/clear_faults) instead of a drive held in FAULT that the bridge calls unlatched."""
    link, inv, samples, clock = manual
    feed(inv, 0)
    wait_for(lambda: samples, 5, what='first sample')
    link.set_forwarding(True)
    assert link.command(0, 1.0, 2.0, True) is None
    send(inv, proto.encode_status(1, FAULT, 0b100000, 300.0))     # command_timeout trip
    for f in proto.encode_sample(1, 1.0, 0.5, 0.0, 0.0):
        send(inv, f)
    wait_for(lambda: link.fault_latched is not None, 5, what='the fault latched')
    assert link.command(1, 1.0, 2.0, True) is None                 # held: keeps commands fresh
    ok, why = link.clear_faults()
    assert ok and link.fault_latched is None
    clock.t += 0.06                          # > command_timeout: no command since the clear
    link.check_watchdogs()
    assert link.command_timed_out and link.confirm_disabled
    send(inv, proto.encode_status(2, FAULT, 0b100000, 300.0))     # still FAULT
    wait_for(lambda: link.fault_latched is not None, 5, what='the fault latched again')
    assert link.counters['faults_latched'] == 2
    assert link.health()[1].startswith('drive FAULT: command_timeout')
    feed(inv, 3, status=False)
    wait_for(lambda: len(samples) == 3, 5, what='sample 3')
    assert link.command(3, 1.0, 2.0, True) is None                 # answered disabled
    ok, why = link.clear_faults()                                  # a new clear works
    assert ok and 'command_timeout cleared' in why, why
