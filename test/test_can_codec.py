"""The compiled codec (drive_can/codec.py) against cantools' own encode/decode, bit-exactly.

Our DBC and a second DBC written here with the layouts ours does not have
(Motorola signals, fields across byte boundaries, mixed byte orders in one frame,
odd lengths, signed sub-byte fields, offsets, a negative scale, integer scaling,
64-bit fields, choices, a signal without a range), each message compiled both
ways (struct and bits, where struct applies). No ROS, no bus.
"""
from __future__ import annotations

import math
import random

import cantools
import pytest

from pmsm_control.drive_can import protocol as P
from pmsm_control.drive_interface import FAULT_NAMES, DriveState, Fault
from pmsm_control.drive_can.codec import MessageCodec, ProtocolError, SignalRangeError

proto = P.DriveProtocol()
OURS = proto.db

OTHER_DBC = '''VERSION ""
NS_ :
BS_:
BU_: A B

BO_ 512 Mixed: 8 A
 SG_ be12 : 7|12@0+ (0.5,-10) [-10|2037.5] "" B
 SG_ be3s : 11|3@0- (1,0) [-4|3] "" B
 SG_ le1 : 8|1@1+ (1,0) [0|1] "" B
 SG_ le13s : 16|13@1- (0.25,0) [-1024|1023.75] "" B
 SG_ le19 : 29|19@1+ (-0.1,100) [-52328.7|100] "" B
 SG_ be16s : 55|16@0- (0.01,0) [-327.68|327.67] "" B

BO_ 513 Motorola: 6 A
 SG_ a : 7|16@0- (0.001,0) [-32.768|32.767] "" B
 SG_ b : 23|8@0+ (1,0) [0|255] "" B
 SG_ c : 31|4@0+ (1,0) [0|10] "" B
 SG_ d : 27|4@0- (1,0) [-8|7] "" B
 SG_ e : 39|16@0+ (2,-3) [-3|131067] "" B

BO_ 514 Wide: 8 A
 SG_ w : 0|64@1- (1,0) [0|0] "" B

BO_ 515 Odd: 3 A
 SG_ o1 : 0|1@1+ (1,0) [0|1] "" B
 SG_ o7 : 1|7@1+ (0.5,0.25) [0.25|63.75] "" B
 SG_ o15s : 15|15@0- (0.5,0) [-8192|8191.5] "" B
 SG_ o1b : 16|1@1+ (1,0) [0|1] "" B

VAL_ 513 c 15 "Invalid" 0 "Off" ;
'''
OTHER = cantools.database.load_string(OTHER_DBC, database_format='dbc', strict=True)
MESSAGES = [(OURS, m.name) for m in OURS.messages] + [(OTHER, m.name) for m in OTHER.messages]


def same(a, b) -> bool:
    """Equal, of the same type, and for floats of the same sign (0.0 vs -0.0)."""
    if type(a) is not type(b) or a != b:
        return False
    return not isinstance(a, float) or math.copysign(1.0, a) == math.copysign(1.0, b)


def raw_range(sig) -> tuple[int, int]:
    n = sig.length
    return (-(1 << n - 1), (1 << n - 1) - 1) if sig.is_signed else (0, (1 << n) - 1)


def scaled_range(sig) -> tuple[float, float]:
    lo, hi = raw_range(sig)
    ends = sorted((lo * sig.scale + sig.offset, hi * sig.scale + sig.offset))
    return (ends[0] if sig.minimum is None else sig.minimum,
            ends[1] if sig.maximum is None else sig.maximum)


def random_value(sig, rng: random.Random):
    """A value cantools accepts in strict mode: on the LSB grid, or up to +-1/2 LSB off it."""
    lo, hi = scaled_range(sig)
    if sig.scale == 1 and sig.offset == 0:
        rlo, rhi = int(lo), int(hi)                  # exact, also for 64-bit fields
    else:
        rlo, rhi = sorted((round((lo - sig.offset) / sig.scale),
                           round((hi - sig.offset) / sig.scale)))
    raw = rng.choice((rlo, rhi, rng.randint(rlo, rhi), rng.randint(rlo, rhi)))
    if sig.scale == 1 and sig.offset == 0 and rng.random() < 0.5:
        return raw                                   # ints stay ints
    delta = rng.choice((0.0, 0.5, -0.5, 0.49999, -0.49999, rng.uniform(-0.5, 0.5)))
    return min(max(raw * sig.scale + sig.offset + delta * sig.scale, lo), hi)


def codecs(db, name):
    msg = db.get_message_by_name(name)
    out = [MessageCodec(msg, kind='bits')]
    if out[0].kind == 'bits' and MessageCodec(msg).kind == 'struct':
        out.append(MessageCodec(msg))
    return msg, out


def test_each_message_gets_the_expected_layout():
    kinds = {(db is OURS, n): MessageCodec(db.get_message_by_name(n)).kind for db, n in MESSAGES}
    assert kinds == {(True, 'DriveCommand'): 'struct', (True, 'DriveFeedbackMotion'): 'bits',
                     (True, 'DriveFeedbackCurrent'): 'struct', (True, 'DriveStatus'): 'struct',
                     (False, 'Mixed'): 'bits', (False, 'Motorola'): 'struct',
                     (False, 'Wide'): 'struct', (False, 'Odd'): 'bits'}
    assert MessageCodec(OTHER.get_message_by_name('Motorola')).struct.format == '>hBBH'
    with pytest.raises(ProtocolError, match='Mixed: layout does not fit a struct'):
        MessageCodec(OTHER.get_message_by_name('Mixed'), kind='struct')


@pytest.mark.parametrize('db,name', MESSAGES, ids=[n for _, n in MESSAGES])
def test_encode_is_bit_exact_with_cantools(db, name):
    rng = random.Random(name)
    msg, compiled = codecs(db, name)
    for _ in range(1500):
        values = {s.name: random_value(s, rng) for s in msg.signals}
        want = msg.encode(values, scaling=True, strict=True)
        for c in compiled:
            got = c.encode(*(values[n] for n in c.signals))
            assert got == want, (c.kind, values, got.hex(), want.hex())


@pytest.mark.parametrize('db,name', MESSAGES, ids=[n for _, n in MESSAGES])
def test_decode_is_bit_exact_with_cantools(db, name):
    rng = random.Random(name)
    msg, compiled = codecs(db, name)
    payloads = [bytes(msg.length), b'\xff' * msg.length,
                *(rng.randbytes(msg.length) for _ in range(2000))]
    for data in payloads:
        want = msg.decode(data, decode_choices=False, scaling=True)
        for c in compiled:
            got = c.decode(bytearray(data) if rng.random() < 0.5 else data)
            assert all(same(g, want[n]) for g, n in zip(got, c.signals)), \
                (c.kind, data.hex(), got, want)


def test_edge_values_of_our_frames():
    # Range ends, +-1/2 LSB around zero and the ends, negatives, theta's top code.
    cases = {
        'DriveCommand': [(0, 0, -327.68, 327.67, 0), (255, 255, 0.005, -0.005, 1),
                         (1, 2, 0.015, -0.015, 1), (3, 4, 327.665, -327.675, 0),
                         (5, 6, -0.0, 1e-300, 1)],
        'DriveFeedbackMotion': [(0, -838.8608, 0.0), (255, 838.8607, 65535 * proto.theta_lsb),
                                (1, -0.00005, 65534.5 * proto.theta_lsb),
                                (2, 0.00015, 0.5 * proto.theta_lsb)],
        'DriveFeedbackCurrent': [(0, -32.768, 32.767, 0), (9, -0.0005, 0.0005, 255),
                                 (9, -0.0015, 0.0025, 8)],
        'DriveStatus': [(0, 0, *[0] * 8, 0.0), (255, 15, *[1] * 8, 655.35),
                        (7, 2, 1, 0, 1, 0, 1, 0, 1, 0, 0.005)],
    }
    for name, rows in cases.items():
        msg, compiled = codecs(OURS, name)
        for row in rows:
            values = dict(zip(P._EXPECTED[name], row))
            want = msg.encode(values, scaling=True, strict=True)
            back = msg.decode(want, decode_choices=False)
            for c in compiled:
                assert c.encode(*row) == want, (name, row)
                assert all(same(g, back[n]) for g, n in zip(c.decode(want), c.signals))
    top = proto.codecs['DriveFeedbackMotion'].encode(0, 0.0, 65535 * proto.theta_lsb)
    assert top[4:6] == b'\xff\xff'


def test_clamp_saturates_like_min_max_and_checks_name_the_signal():
    for db, name in MESSAGES:
        msg, compiled = codecs(db, name)
        for c in compiled:
            for i, s in enumerate(c.layouts):
                base = [s2.lo for s2 in c.layouts]       # every other signal in range
                for bad, end in ((s.hi + abs(s.scale) * 3 + 1, s.hi), (s.lo - abs(s.scale) * 3 - 1,
                                                                       s.lo)):
                    row = list(base)
                    row[i] = bad
                    if s.choices and round((bad - s.offset) / s.scale) in s.choices:
                        continue
                    with pytest.raises(SignalRangeError, match=rf'^{name}\.{s.name}: .* outside'):
                        c.encode(*row)
                    row_end = list(base)
                    row_end[i] = end
                    assert c.encode(*row, clamp=True) == c.encode(*row_end)
                for nan in (math.nan, math.inf, -math.inf):
                    row = list(base)
                    row[i] = nan
                    with pytest.raises(SignalRangeError, match=rf'^{name}\.{s.name}: not finite'):
                        c.encode(*row, clamp=True)


def test_a_named_raw_code_passes_the_range_check_as_in_cantools():
    msg = OTHER.get_message_by_name('Motorola')
    c = MessageCodec(msg)
    values = {'a': 1.0, 'b': 2, 'c': 15, 'd': -1, 'e': 7}      # c = 15 "Invalid" > max 10
    assert c.encode(*values.values()) == msg.encode(values, strict=True)
    with pytest.raises(SignalRangeError, match=r'Motorola\.c: 14 outside \[0, 10\]'):
        c.encode(1.0, 2, 14, -1, 7)


def test_unsupported_dbc_contents_are_named():
    def only(text: str):
        db = cantools.database.load_string('VERSION ""\nNS_ :\nBS_:\nBU_: A\n' + text,
                                           database_format='dbc', strict=True)
        return db.messages[0]
    with pytest.raises(ProtocolError, match=r'F\.x: IEEE float'):
        MessageCodec(only('BO_ 1 F: 4 A\n SG_ x : 0|32@1- (1,0) [0|0] "" A\n'
                          'SIG_VALTYPE_ 1 x : 1;\n'))
    with pytest.raises(ProtocolError, match='M: multiplexed'):
        MessageCodec(only('BO_ 2 M: 2 A\n SG_ sel M : 0|8@1+ (1,0) [0|0] "" A\n'
                          ' SG_ v m0 : 8|8@1+ (1,0) [0|0] "" A\n'))
    with pytest.raises(ProtocolError, match=r'R\.x: range \[0, 300\] needs raw 300, the 8-bit '
                                            r'unsigned field holds 0\.\.255'):
        MessageCodec(only('BO_ 3 R: 1 A\n SG_ x : 0|8@1+ (1,0) [0|300] "" A\n'))
    msg = OURS.get_message_by_name('DriveCommand')
    with pytest.raises(ProtocolError, match='DriveCommand: signals'):
        MessageCodec(msg, ('counter', 'u_d'))


def test_a_dbc_the_codec_cannot_compile_is_refused_naming_the_file(tmp_path):
    text = P.default_dbc_path().read_text()
    bad = tmp_path / 'wide_range.dbc'
    bad.write_text(text.replace('SG_ i_d : 8|16@1- (0.001,0) [-32.768|32.767]',
                                'SG_ i_d : 8|16@1- (0.001,0) [-40|40]'))
    with pytest.raises(ProtocolError, match=r'wide_range\.dbc: DriveFeedbackCurrent\.i_d: '
                                            r'range \[-40, 40\] needs raw -40000'):
        P.DriveProtocol(bad)


# ---- DriveProtocol: the same bytes and values as its cantools implementation had ----
def legacy_encode(name: str, values: dict, clamp: bool) -> bytes:
    """What DriveProtocol did before the codec: range/clamp by hand, then cantools."""
    msg = OURS.get_message_by_name(name)
    checked = {}
    for n, v in values.items():
        s = msg.get_signal_by_name(n)
        if s.scale != 1:
            v = float(v)
            v = min(max(v, s.minimum), s.maximum) if clamp else v
        checked[n] = v
    return msg.encode(checked, scaling=True, strict=True)


def test_drive_protocol_encodes_as_with_cantools():
    rng = random.Random(7)
    lsb = proto.theta_lsb
    for _ in range(2000):
        k, a = rng.randrange(256), rng.randrange(256)
        u = [rng.choice((rng.uniform(-400, 400), rng.uniform(-327.68, 327.67),
                         round(rng.uniform(-300, 300), 2) + 0.005)) for _ in range(2)]
        en = rng.random() < 0.5
        clamp = rng.random() < 0.5
        if clamp or all(-327.68 <= x <= 327.67 for x in u):
            assert proto.encode_command(k, a, *u, en, clamp=clamp) == (0x110, legacy_encode(
                'DriveCommand', dict(counter=k, answers=a, u_d=u[0], u_q=u[1],
                                     enable=int(en)), True))
        omega, theta = rng.uniform(-900, 900), rng.uniform(-20, 20)
        raw = round((theta % (2 * math.pi)) / lsb) % 65536
        assert proto.encode_motion(k, omega, theta) == (0x120, legacy_encode(
            'DriveFeedbackMotion', dict(counter=k, omega=omega, theta=raw * lsb), True))
        i = [rng.uniform(-40, 40), rng.uniform(-32.768, 32.767)]
        assert proto.encode_current(k, *i, a) == (0x121, legacy_encode(
            'DriveFeedbackCurrent', dict(counter=k, i_d=i[0], i_q=i[1], applied=a), True))
        st, faults, u_dc = rng.randrange(3), rng.randrange(256), rng.uniform(-10, 700)
        values = dict(counter=k, state=st, u_dc=u_dc,
                      **{f'fault_{f}': faults >> j & 1 for j, f in enumerate(FAULT_NAMES)})
        assert proto.encode_status(k, st, faults, u_dc) == (0x130, legacy_encode(
            'DriveStatus', values, True))


def test_drive_protocol_decodes_as_with_cantools():
    rng = random.Random(8)
    for fid, cls in ((0x110, P.Command), (0x120, P.Motion), (0x121, P.Current),
                     (0x130, P.Status)):
        msg = OURS.get_message_by_frame_id(fid)
        for _ in range(1000):
            data = rng.randbytes(msg.length)
            v = msg.decode(data, decode_choices=False)
            got = proto.decode(fid, bytearray(data))
            assert type(got) is cls
            if cls is P.Command:
                want = (v['counter'], v['answers'], v['u_d'], v['u_q'], bool(v['enable']))
            elif cls is P.Status:
                # typed: a known state as DriveState, the fault bits as Fault
                state = int(v['state'])
                want = (v['counter'], DriveState(state) if state in set(DriveState) else state,
                        Fault(sum(int(v[f'fault_{f}']) << j for j, f in enumerate(FAULT_NAMES))),
                        v['u_dc'])
            else:
                want = tuple(v[n] for n in cls._fields)
            assert all(same(g, w) for g, w in zip(got, want)), (got, want)
    # Other byte containers, as cantools took them (bytes(data)).
    _, data = proto.encode_current(3, 1.5, -2.25, 2)
    for form in (memoryview(data), list(data)):
        assert proto.decode(0x121, form) == (3, 1.5, -2.25, 2)


def test_drive_protocol_errors_name_the_signal():
    with pytest.raises(SignalRangeError, match=r'DriveCommand\.answers: must be an int'):
        proto.encode_command(0, 256, 0.0, 0.0, True)
    with pytest.raises(SignalRangeError, match=r'DriveCommand\.counter: must be an int'):
        proto.encode_command(1.0, 0, 0.0, 0.0, True)
    with pytest.raises(SignalRangeError, match=r'DriveCommand\.u_d: -400 outside '
                                               r'\[-327\.68, 327\.67\]'):
        proto.encode_command(0, 0, -400.0, 0.0, True)
    with pytest.raises(SignalRangeError, match=r'DriveFeedbackCurrent\.i_q: not finite \(nan\)'):
        proto.encode_current(0, 0.0, math.nan)
    with pytest.raises(SignalRangeError, match=r'DriveFeedbackMotion\.omega: not finite'):
        proto.encode_motion(0, math.inf, 0.0)
    with pytest.raises(SignalRangeError, match=r'DriveFeedbackMotion\.counter'):
        proto.encode_motion(-1, 0.0, 0.0)
    with pytest.raises(SignalRangeError, match=r'DriveStatus\.u_dc: 700 outside'):
        proto.encode_status(0, 0, 0, 700.0, clamp=False)
    with pytest.raises(SignalRangeError, match=r'DriveStatus\.counter'):
        proto.encode_status(300, 0, 0, 300.0)
    with pytest.raises(ValueError):                     # float('volts'), as before
        proto.encode_command(0, 0, 'volts', 0.0, True)
    assert proto.decode(*proto.encode_command(0, 0, '1.5', 0.0, True)).u_d == 1.5
    # decode: extended before unknown before remote; DLC names the frame.
    with pytest.raises(P.UnknownFrameError, match='extended ID 0x000007FF'):
        proto.decode(0x7FF, b'', is_extended_id=True, is_remote_frame=True)
    with pytest.raises(P.UnknownFrameError, match='unknown ID 0x7FF'):
        proto.decode(0x7FF, b'', is_remote_frame=True)
    with pytest.raises(P.FrameLengthError, match=r'DriveCommand \(0x110\): DLC 8, expected 7'):
        proto.decode(0x110, bytes(8))
