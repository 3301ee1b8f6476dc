"""The CAN protocol (config/pmsm_drive.dbc via drive_can/protocol.py), no ROS, no bus."""
from __future__ import annotations

import math
import random

import pytest

from pmsm_control.drive_can import counters
from pmsm_control.drive_can import protocol as P
from pmsm_control.drive_can.bus_load import frame_bits
from pmsm_control.drive_can.pairing import SampleAssembler
from pmsm_control.drive_interface import DriveState, fault_names, split_status_word, status_word

proto = P.DriveProtocol()


def test_ids_lengths_and_cycle_times_come_from_the_dbc():
    assert (proto.command_id, proto.motion_id, proto.current_id, proto.status_id) == \
        (0x110, 0x120, 0x121, 0x130)
    assert [proto.length(i) for i in (0x110, 0x120, 0x121, 0x130)] == [7, 6, 6, 5]
    assert proto.cycle_time(0x110) == pytest.approx(1e-3)
    assert proto.cycle_time(0x130) == pytest.approx(10e-3)


def test_command_round_trip_within_half_an_lsb():
    rng = random.Random(1)
    lsb = proto.lsb('DriveCommand', 'u_d')
    for _ in range(500):
        c = (rng.randrange(256), rng.randrange(256), rng.uniform(-327.6, 327.6),
             rng.uniform(-327.6, 327.6), rng.random() < 0.5)
        fid, data = proto.encode_command(*c)
        assert fid == 0x110 and len(data) == 7
        d = proto.decode(fid, data)
        assert isinstance(d, P.Command)
        assert (d.counter, d.answers, d.enable) == (c[0], c[1], c[4])
        assert abs(d.u_d - c[2]) <= lsb / 2 + 1e-12
        assert abs(d.u_q - c[3]) <= lsb / 2 + 1e-12


def test_feedback_round_trip_within_half_an_lsb():
    rng = random.Random(2)
    lw = proto.lsb('DriveFeedbackMotion', 'omega')
    lt = proto.theta_lsb
    li = proto.lsb('DriveFeedbackCurrent', 'i_q')
    for _ in range(500):
        k = rng.randrange(256)
        omega, theta = rng.uniform(-800, 800), rng.uniform(0, 2 * math.pi)
        i_d, i_q = rng.uniform(-32, 32), rng.uniform(-32, 32)
        m, c = (proto.decode(*f) for f in proto.encode_sample(k, omega, theta, i_d, i_q))
        assert m.counter == c.counter == k
        assert abs(m.omega - omega) <= lw / 2 + 1e-12
        # Angle error measured on the circle (2 pi - tiny encodes as 0).
        err = (m.theta - theta + math.pi) % (2 * math.pi) - math.pi
        assert abs(err) <= lt / 2 + 1e-12
        assert 0.0 <= m.theta < 2 * math.pi
        assert abs(c.i_d - i_d) <= li / 2 + 1e-12 and abs(c.i_q - i_q) <= li / 2 + 1e-12


def test_theta_wraps_into_one_turn():
    for theta, expect in ((2 * math.pi - 1e-7, 0.0), (-0.5, 2 * math.pi - 0.5),
                          (4 * math.pi + 1.0, 1.0)):
        m = proto.decode(*proto.encode_motion(0, 0.0, theta))
        assert m.theta == pytest.approx(expect, abs=proto.theta_lsb)


def test_theta_top_raw_code_encodes():
    # The DBC's theta maximum must admit raw 65535 (= 65535 LSB, just below 2 pi): it
    # once read 6.283089433 < 65535 LSB and angles within ~1 LSB of 2 pi failed.
    lsb = proto.theta_lsb
    lo, hi = proto.signal_range('DriveFeedbackMotion', 'theta')
    assert lo == 0.0 and hi >= 65535 * lsb
    top = proto.decode(*proto.encode_motion(0, 0.0, 65535 * lsb))
    assert top.theta == pytest.approx(65535 * lsb, abs=1e-12)
    assert proto.decode(*proto.encode_motion(0, 0.0, 65535.4 * lsb)).theta == top.theta
    # 2 pi - 1e-9 is nearer raw 65536 = raw 0 on the circle: it wraps, never fails.
    assert proto.decode(*proto.encode_motion(0, 0.0, 2 * math.pi - 1e-9)).theta == 0.0


def test_status_round_trip_and_status_word():
    for state in DriveState:
        for faults in (0, 1, 0b10100000, 255):
            s = proto.decode(*proto.encode_status(17, state, faults, 311.23))
            assert (s.counter, s.state, s.faults) == (17, state, faults)
            assert s.u_dc == pytest.approx(311.23, abs=0.005)
            assert split_status_word(status_word(state, faults)) == (state, faults)
    assert fault_names(0b100001) == ['overcurrent', 'command_timeout']


def test_resolution_is_far_below_what_the_controller_resolves():
    # docs/can_protocol.md: speed LSB vs the paper's +-2 r/min steady band, voltage
    # LSB vs the R_s * i error it causes, current LSB vs i_max.
    assert proto.lsb('DriveFeedbackMotion', 'omega') < (2 * 2 * math.pi / 60) / 1000
    assert proto.lsb('DriveCommand', 'u_q') / 0.92 < 0.02      # A of steady i error, R_s
    assert proto.lsb('DriveFeedbackCurrent', 'i_q') <= 1e-3 * 10.0   # <= 0.1 % of i_max


def test_out_of_range_raises_or_clamps():
    with pytest.raises(P.SignalRangeError, match=r'DriveCommand\.u_q: 400 outside'):
        proto.encode_command(0, 0, 0.0, 400.0, True)
    c = proto.decode(*proto.encode_command(0, 0, -400.0, 400.0, True, clamp=True))
    assert (c.u_d, c.u_q) == (pytest.approx(-327.68), pytest.approx(327.67))
    m = proto.decode(*proto.encode_motion(0, 1e4, 0.0))         # feedback clamps by default
    assert m.omega == pytest.approx(838.8607)
    with pytest.raises(P.SignalRangeError, match='omega'):
        proto.encode_motion(0, 1e4, 0.0, clamp=False)
    for bad in (math.nan, math.inf):
        with pytest.raises(P.SignalRangeError, match='not finite'):
            proto.encode_command(0, 0, bad, 0.0, True, clamp=True)
        with pytest.raises(P.SignalRangeError, match='not finite'):
            proto.encode_motion(0, 0.0, bad)
    for bad in (256, -1, 1.0, True):
        with pytest.raises(P.SignalRangeError, match='counter'):
            proto.encode_current(bad, 0.0, 0.0)
    with pytest.raises(P.SignalRangeError, match='state'):
        proto.encode_status(0, 7, 0, 300.0)
    with pytest.raises(P.SignalRangeError, match='faults'):
        proto.encode_status(0, 0, 256, 300.0)


def test_malformed_frames_are_rejected_with_the_reason():
    with pytest.raises(P.UnknownFrameError, match='unknown ID 0x7FF'):
        proto.decode(0x7FF, bytes(8))
    with pytest.raises(P.UnknownFrameError, match='extended'):
        proto.decode(0x120, bytes(6), is_extended_id=True)
    with pytest.raises(P.UnknownFrameError, match='remote'):
        proto.decode(0x120, b'', is_remote_frame=True)
    _, data = proto.encode_motion(1, 1.0, 1.0)
    for bad in (data[:-1], data + b'\0', b''):
        with pytest.raises(P.FrameLengthError, match=rf'DriveFeedbackMotion.*DLC {len(bad)}, '
                                                     r'expected 6'):
            proto.decode(0x120, bad)


def test_counter_tracker_unwraps_and_detects_duplicate_and_stale():
    t = counters.CounterTracker()
    seqs = [t.update(k % 256) for k in range(250, 520)]
    assert seqs == list(range(270))                 # across two wraps
    with pytest.raises(counters.CounterError, match='duplicate') as err:
        t.update(519 % 256)
    assert err.value.kind == 'duplicate'
    with pytest.raises(counters.CounterError) as err:
        t.update(510 % 256)
    assert err.value.kind == 'stale'
    assert t.update(523 % 256) == 273 and t.gap == 3   # 520..522 lost


def test_counter_tracker_resyncs_after_a_sender_restart():
    t = counters.CounterTracker(resync_after=3)
    for k in range(100):
        t.update(k)
    for k in (0, 1):                                 # restarted sender: looks stale
        with pytest.raises(counters.CounterError):
            t.update(k)
    assert t.update(2) == 100 and t.resyncs == 1     # accepted, sequence continues
    assert t.update(3) == 101
    t.reset()
    assert t.update(200) == 102                      # after reset: no stale check


def test_counter_tracker_resends_keep_seq_and_congruence():
    # The bridge's mode: seq = counter (mod 256); the same counter again is a resend
    # of the same sample (same seq), also right after a reset (feedback timeout).
    t = counters.CounterTracker(resync_after=3, resends=True)
    assert t.update(250) == 250 and not t.resent         # first sample: seq = counter
    assert [t.update(k % 256) for k in range(251, 260)] == list(range(251, 260))
    assert t.update(259 % 256) == 259 and t.resent and t.gap == 0   # resend, no raise
    t.reset()                                            # feedback timeout
    assert t.update(259 % 256) == 259 and t.resent       # resend after it: same seq
    assert t.update(260 % 256) == 260 and not t.resent   # then new samples
    t.reset()
    assert t.update(7) == 263 and t.gap == 2             # new epoch: congruent seq
    for k in (0, 1):                                     # restarted sender: stale...
        with pytest.raises(counters.CounterError, match='stale'):
            t.update(k)
    assert t.update(2) == 258 + 256 and t.resyncs == 1   # ...accepted, congruent, later
    assert t.update(3) == 259 + 256


def test_assembler_pairs_halves_of_one_sample_only():
    a = SampleAssembler()
    m = [P.Motion(k, float(k), 0.1 * k) for k in range(5)]
    c = [P.Current(k, -1.0 * k, float(k), (k - 2) % 256) for k in range(5)]
    assert a.add(m[0]) is None
    assert a.add(c[0]) == P.Sample(0, 0.0, 0.0, -0.0, 0.0, 254)
    assert a.add(c[1]) is None and a.add(m[1]).counter == 1     # either order
    # Current of sample 2 lost: motion 2 is dropped when sample 3 starts.
    assert a.add(m[2]) is None and a.add(m[3]) is None
    assert a.add(c[3]) == P.Sample(3, 3.0, 0.1 * 3, -3.0, 3.0, 1)
    assert a.unpaired == 1
    # A late (older) half does not destroy the newer pending one.
    assert a.add(m[4]) is None and a.add(c[2]) is None and a.add(c[4]).counter == 4
    assert a.unpaired == 2


def test_bus_load_at_the_default_rates():
    # Standard frame bits with worst-case stuffing: DLC 7 -> 125, 6 -> 115, 5 -> 105.
    assert [frame_bits(n) for n in (0, 5, 6, 7, 8)] == [55, 105, 115, 125, 135]
    assert [frame_bits(n, worst_case=False) for n in (5, 6, 7, 8)] == [87, 95, 103, 111]
    assert frame_bits(8, extended=True) == 160
    worst = proto.bus_load(1e6)
    # command DLC 7, both feedback frames DLC 6 (Current carries ``applied``), status 5
    assert worst == pytest.approx((125 + 115 + 115) * 1e3 / 1e6 + 105 * 100 / 1e6)
    assert proto.bus_load(1e6, worst_case=False) == pytest.approx(
        (103 + 95 + 95) * 1e-3 + 87e-4)
    with pytest.raises(ValueError, match='DLC'):
        frame_bits(9)


def test_bad_dbc_files_are_named(tmp_path):
    with pytest.raises(P.ProtocolError, match='no such DBC file'):
        P.DriveProtocol(tmp_path / 'missing.dbc')
    bad = tmp_path / 'bad.dbc'
    bad.write_text('this is not a DBC\n')
    with pytest.raises(P.ProtocolError, match='bad.dbc: not a usable DBC file'):
        P.DriveProtocol(bad)
    text = P.default_dbc_path().read_text()
    renamed = tmp_path / 'renamed.dbc'
    renamed.write_text(text.replace('DriveStatus', 'DriveState'))
    with pytest.raises(P.ProtocolError, match='message DriveStatus missing'):
        P.DriveProtocol(renamed)
    other = tmp_path / 'other.dbc'
    other.write_text(text.replace(' SG_ i_q ', ' SG_ i_x '))
    with pytest.raises(P.ProtocolError, match='DriveFeedbackCurrent has signals'):
        P.DriveProtocol(other)


def test_node_ids_shift_every_frame_and_stay_disjoint():
    """Node n: the DBC's IDs + n x NODE_ID_STRIDE; nodes 0..max_node_id never share an ID,
    and every node's command still wins arbitration over every node's feedback."""
    assert proto.node_id == 0 and proto.max_node_id == 7
    protos = [P.DriveProtocol(node_id=n) for n in range(proto.max_node_id + 1)]
    ids = [(p.command_id, p.motion_id, p.current_id, p.status_id) for p in protos]
    assert ids[3] == (0x116, 0x126, 0x127, 0x136)
    flat = [i for four in ids for i in four]
    assert len(set(flat)) == len(flat)
    assert max(p.command_id for p in protos) < min(p.motion_id for p in protos)
    p3 = protos[3]
    fid, data = p3.encode_current(9, 1.5, -2.0, 7)
    assert fid == 0x127 and p3.length(fid) == 6 and p3.cycle_time(fid) == pytest.approx(1e-3)
    assert p3.decode(fid, data) == P.Current(9, 1.5, -2.0, 7)
    # another node's frame: not this node's (UnknownFrameError), but known as node 3's
    with pytest.raises(P.UnknownFrameError):
        proto.decode(fid, data)
    assert proto.other_node(fid) == 3 and p3.other_node(fid) is None
    assert proto.other_node(0x7FF) is None
    # node 8 would put its commands onto node 0's motion ID (0x110 + 16 = 0x120)
    assert P.max_node_id([0x110, 0x120, 0x121, 0x130]) == 7
    for bad in (8, -1, 1.0, True):
        with pytest.raises(P.ProtocolError, match=r'node_id: must be an int in 0\.\.7'):
            P.DriveProtocol(node_id=bad)
