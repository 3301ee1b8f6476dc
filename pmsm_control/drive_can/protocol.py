"""The CAN protocol between drive_bridge and the inverter (config/pmsm_drive.dbc).

The frames, signals and scaling are defined once, in the DBC file, and read with
cantools; encoding and decoding run through a codec compiled from cantools'
signal objects when the DBC is loaded (drive_can/codec.py: same bytes, same
rounding, ~20x faster than cantools' own encode/decode). This module adds what a DBC cannot say: the checks a receiver must make of
one frame (unknown ID, wrong DLC) and the typed frames. The rolling counters are
drive_can/counters.py, the pairing of the two feedback frames of one sample
drive_can/pairing.py, the bus-load arithmetic drive_can/bus_load.py. No ROS and no python-can import: frames are
``(arbitration_id, bytes)`` pairs; drive_can/bus.py turns them into python-can
messages. Units are SI (rad/s, rad, A, V), see docs/can_protocol.md.

Frames (11-bit IDs, lower ID wins arbitration):
    0x110 DriveCommand          counter, answers, u_d, u_q, enable   (Controller -> Inverter)
    0x120 DriveFeedbackMotion   counter, omega, theta                 (Inverter -> Controller)
    0x121 DriveFeedbackCurrent  counter, i_d, i_q, applied            (Inverter -> Controller)
    0x130 DriveStatus           counter, state, fault_*, u_dc         (Inverter -> Controller)

These are the IDs of node 0. Several drives share one bus by their **node ID** n
(drive_bridge's and motor_sim's ``node_id`` parameter, one per axis): every frame of
node n has the DBC's ID plus the axis offset ``n * NODE_ID_STRIDE``, as CANopen adds
the node ID to a function code. With the DBC's IDs and a stride of 2 the nodes 0..7
(``max_node_id``) get disjoint IDs: 0x110..0x11E commands, 0x120..0x12E motion
(even), 0x121..0x12F current (odd), 0x130..0x13E status; every command still wins
arbitration over every feedback frame. The layouts stay the DBC's; only the ID moves.

The measurement of one sample t_k (DESIGN.md, "Timing of one sample") is the pair
Motion(k) + Current(k) with the same 8-bit counter k mod 256; the command computed
from it carries ``answers = k mod 256``. Current(k) also carries ``applied``: the
counter of the DriveCommand the plant ran on over [t_{k-1}, t_k) (the one held for
most of that period's PWM updates), so the controller knows which command acted.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import NamedTuple, Union

import cantools

from pmsm_control.config_files import package_config
from pmsm_control.drive_can.bus_load import frame_bits

# ProtocolError and SignalRangeError live in codec.py (the compiled codec raises them
# too); callers import them from here as before.
from pmsm_control.drive_can.codec import (MessageCodec, ProtocolError,  # noqa: F401
                                          SignalRangeError)

# Drive states, fault bits and the counter modulo are the loop interface's
# (drive_interface.py), defined there once.
from pmsm_control.drive_interface import COUNTER_MODULO, FAULT_NAMES, DriveState, Fault  # noqa: E402

# The frames this module expects in the DBC: name -> signals, in payload order.
_EXPECTED = {
    'DriveCommand': ('counter', 'answers', 'u_d', 'u_q', 'enable'),
    'DriveFeedbackMotion': ('counter', 'omega', 'theta'),
    'DriveFeedbackCurrent': ('counter', 'i_d', 'i_q', 'applied'),
    'DriveStatus': ('counter', 'state', *(f'fault_{n}' for n in FAULT_NAMES), 'u_dc'),
}


class UnknownFrameError(ProtocolError):
    """Arbitration ID (or an extended/remote frame) not in the protocol."""


class FrameLengthError(ProtocolError):
    """Data length differs from the DBC's DLC for this ID."""


class Command(NamedTuple):
    counter: int     # rolling counter of command frames, mod 256
    answers: int     # counter of the feedback sample this command answers
    u_d: float       # V
    u_q: float       # V
    enable: bool


class Motion(NamedTuple):
    counter: int     # inverter sample counter k mod 256
    omega: float     # mechanical speed, rad/s
    theta: float     # mechanical angle, rad, [0, 2 pi)


class Current(NamedTuple):
    counter: int
    i_d: float       # A
    i_q: float       # A
    applied: int     # counter of the DriveCommand applied over the period ending here


class Status(NamedTuple):
    counter: int     # sample counter at which the status was taken
    state: int       # a DriveState
    faults: int      # Fault bits
    u_dc: float      # V


class Sample(NamedTuple):
    """One consistent inverter sample: Motion and Current with the same counter."""

    counter: int
    omega: float
    theta: float
    i_d: float
    i_q: float
    applied: int     # DriveCommand counter applied over [t_{k-1}, t_k) (Current.applied)


Frame = Union[Command, Motion, Current, Status]

_STATES = {int(s): s for s in DriveState}

#: ID offset between two consecutive node IDs (module docstring)
NODE_ID_STRIDE = 2
_MAX_STANDARD_ID = 0x7FF


def max_node_id(base_ids, stride: int = NODE_ID_STRIDE) -> int:
    """The largest n such that nodes 0..n have pairwise disjoint 11-bit IDs."""
    n = 0
    while True:
        ids = [b + k * stride for b in base_ids for k in range(n + 2)]
        if max(ids) > _MAX_STANDARD_ID or len(set(ids)) != len(ids):
            return n
        n += 1

# Frames whose decoded signals (in _EXPECTED order) are the NamedTuple's fields as
# they are: the compiled decoder builds these directly.
_RESULT = {'DriveFeedbackMotion': Motion, 'DriveFeedbackCurrent': Current}


def default_dbc_path() -> Path:
    """config/pmsm_drive.dbc of the source tree, else of the installed package share."""
    return package_config('pmsm_drive.dbc')


class DriveProtocol:
    """Encoder/decoder of the four frames, built from the DBC file.

    Encoding rounds to the nearest LSB (cantools' arithmetic, in the compiled
    codec of drive_can/codec.py). ``clamp=True`` saturates a value
    outside the signal's range to the range end (what an ADC or a PWM stage does at
    full scale); ``clamp=False`` raises SignalRangeError. Non-finite values always
    raise. theta is wrapped into [0, 2 pi) before encoding. ``node_id``: the axis
    (module docstring); every ID is the DBC's plus ``node_id * NODE_ID_STRIDE``.
    """

    def __init__(self, dbc_path: str | Path | None = None, node_id: int = 0):
        path = Path(dbc_path) if dbc_path else default_dbc_path()
        try:
            self.db = cantools.database.load_file(str(path), database_format='dbc',
                                                  strict=True)
        except FileNotFoundError:
            raise ProtocolError(f'{path}: no such DBC file') from None
        except Exception as exc:  # noqa: BLE001 - cantools raises many types
            raise ProtocolError(f'{path}: not a usable DBC file ({exc})') from None
        self.path = path
        self._msg = {}
        for name, signals in _EXPECTED.items():
            try:
                msg = self.db.get_message_by_name(name)
            except KeyError:
                raise ProtocolError(f'{path}: message {name} missing') from None
            have = tuple(s.name for s in msg.signals)
            if set(have) != set(signals):
                raise ProtocolError(f'{path}: {name} has signals {have}, expected {signals}')
            if msg.is_extended_frame:
                raise ProtocolError(f'{path}: {name} must use an 11-bit ID')
            self._msg[name] = msg
        bases = [m.frame_id for m in self._msg.values()]
        self.max_node_id = max_node_id(bases)
        if isinstance(node_id, bool) or not isinstance(node_id, int) or \
                not 0 <= node_id <= self.max_node_id:
            raise ProtocolError(f'node_id: must be an int in 0..{self.max_node_id} (the IDs of '
                                f'{path} plus node_id x {NODE_ID_STRIDE} must stay disjoint), '
                                f'got {node_id!r}')
        self.node_id = node_id
        offset = node_id * NODE_ID_STRIDE
        self._id = {name: m.frame_id + offset for name, m in self._msg.items()}
        self.command_id = self._id['DriveCommand']
        self.motion_id = self._id['DriveFeedbackMotion']
        self.current_id = self._id['DriveFeedbackCurrent']
        self.status_id = self._id['DriveStatus']
        self._by_id = {self._id[name]: m for name, m in self._msg.items()}
        # the IDs of the other nodes' frames: another axis's traffic, not an unknown ID
        self._other_nodes = {b + k * NODE_ID_STRIDE: k for b in bases
                             for k in range(self.max_node_id + 1) if k != node_id}
        self._range = {(m.name, s.name): (s.minimum, s.maximum)
                       for m in self._msg.values() for s in m.signals}
        theta = self._msg['DriveFeedbackMotion'].get_signal_by_name('theta')
        self.theta_lsb = theta.scale
        self._theta_steps = 1 << theta.length
        # The fast path: one compiled codec per frame, signals in _EXPECTED order.
        try:
            self.codecs = {name: MessageCodec(self._msg[name], signals,
                                              result=_RESULT.get(name))
                           for name, signals in _EXPECTED.items()}
        except ProtocolError as exc:
            raise ProtocolError(f'{path}: {exc}') from None
        c = self.codecs
        self._enc_command = c['DriveCommand'].encode
        self._enc_motion = c['DriveFeedbackMotion'].encode
        self._enc_current = c['DriveFeedbackCurrent'].encode
        self._enc_status = c['DriveStatus'].encode
        dec_command, dec_status = c['DriveCommand'].decode, c['DriveStatus'].decode

        def decode_command(data) -> Command:
            counter, answers, u_d, u_q, enable = dec_command(data)
            return Command(counter, answers, u_d, u_q, bool(enable))

        def decode_status(data) -> Status:
            counter, state, *bits, u_dc = dec_status(data)   # ints: identity signals
            faults = 0
            for i, bit in enumerate(bits):
                faults |= bit << i
            return Status(counter, _STATES.get(state, state), Fault(faults), u_dc)
        # arbitration ID -> (DLC, decoder of the payload)
        self._rx = {self.command_id: (c['DriveCommand'].length, decode_command),
                    self.motion_id: (c['DriveFeedbackMotion'].length,
                                     c['DriveFeedbackMotion'].decode),
                    self.current_id: (c['DriveFeedbackCurrent'].length,
                                      c['DriveFeedbackCurrent'].decode),
                    self.status_id: (c['DriveStatus'].length, decode_status)}

    # ---- facts from the DBC -------------------------------------------------------
    def message(self, name: str):
        """The cantools Message ``name`` (DriveCommand, DriveFeedbackMotion, ...)."""
        return self._msg[name]

    def lsb(self, message: str, signal: str) -> float:
        """Resolution (scale factor) of a signal, in its SI unit."""
        return self._msg[message].get_signal_by_name(signal).scale

    def signal_range(self, message: str, signal: str) -> tuple[float, float]:
        """(minimum, maximum) a signal can carry, in its SI unit."""
        return self._range[(message, signal)]

    def frame_id(self, name: str) -> int:
        """Arbitration ID of frame ``name`` for this node (the DBC's ID plus the offset)."""
        return self._id[name]

    def other_node(self, arbitration_id: int) -> int | None:
        """The node ID of another node's frame of this protocol, else None."""
        return self._other_nodes.get(arbitration_id)

    def length(self, frame_id: int) -> int:
        """DLC of a frame of the protocol."""
        return self._by_id[frame_id].length

    def cycle_time(self, frame_id: int) -> float | None:
        """Nominal cycle time [s] from the DBC's GenMsgCycleTime, or None."""
        ms = self._by_id[frame_id].cycle_time
        return ms / 1000.0 if ms else None

    # ---- encoding -----------------------------------------------------------------
    # The codec checks finiteness and [minimum, maximum] of every signal (clamping if
    # asked) with the messages 'Message.signal: not finite (...)' / '... outside
    # [lo, hi]'; the checks here are the ones a DBC cannot express. A counter of
    # type int in range takes the fast test; anything else goes to _counter.
    @staticmethod
    def _counter(message: str, counter: int, signal: str = 'counter') -> int:
        if isinstance(counter, bool) or not isinstance(counter, int) or \
                not 0 <= counter < COUNTER_MODULO:
            raise SignalRangeError(f'{message}.{signal}: must be an int in 0..255, '
                                   f'got {counter!r}')
        return counter

    def encode_command(self, counter: int, answers: int, u_d: float, u_q: float,
                       enable: bool, *, clamp: bool = False) -> tuple[int, bytes]:
        if counter.__class__ is not int or not 0 <= counter < COUNTER_MODULO:
            self._counter('DriveCommand', counter)
        if answers.__class__ is not int or not 0 <= answers < COUNTER_MODULO:
            self._counter('DriveCommand', answers, 'answers')
        return self.command_id, self._enc_command(counter, answers, u_d, u_q,
                                                  1 if enable else 0, clamp)

    def disable_command(self, counter: int, answers: int = 0) -> tuple[int, bytes]:
        """A command frame that disables the power stage (zero voltage, enable 0)."""
        return self.encode_command(counter, answers, 0.0, 0.0, False)

    def encode_motion(self, counter: int, omega: float, theta: float, *,
                      clamp: bool = True) -> tuple[int, bytes]:
        theta = float(theta)
        if not math.isfinite(theta):
            raise SignalRangeError(f'DriveFeedbackMotion.theta: not finite ({theta!r})')
        # Wrap on the raw grid so that 2 pi - LSB/4 becomes raw 0, not raw 65536.
        raw = round((theta % (2.0 * math.pi)) / self.theta_lsb) % self._theta_steps
        if counter.__class__ is not int or not 0 <= counter < COUNTER_MODULO:
            self._counter('DriveFeedbackMotion', counter)
        return self.motion_id, self._enc_motion(counter, omega, raw * self.theta_lsb, clamp)

    def encode_current(self, counter: int, i_d: float, i_q: float, applied: int = 0, *,
                       clamp: bool = True) -> tuple[int, bytes]:
        if counter.__class__ is not int or not 0 <= counter < COUNTER_MODULO:
            self._counter('DriveFeedbackCurrent', counter)
        if applied.__class__ is not int or not 0 <= applied < COUNTER_MODULO:
            self._counter('DriveFeedbackCurrent', applied, 'applied')
        return self.current_id, self._enc_current(counter, i_d, i_q, applied, clamp)

    def encode_status(self, counter: int, state: int, faults: int, u_dc: float, *,
                      clamp: bool = True) -> tuple[int, bytes]:
        n = 'DriveStatus'
        if state not in _STATES:
            raise SignalRangeError(f'{n}.state: must be one of '
                                   f'{", ".join(f"{s.value} ({s.name})" for s in DriveState)}, '
                                   f'got {state!r}')
        if isinstance(faults, bool) or not isinstance(faults, int) or not 0 <= faults < 256:
            raise SignalRangeError(f'{n}.faults: must be an int in 0..255, got {faults!r}')
        self._counter(n, counter)
        return self.status_id, self._enc_status(
            counter, state, *(faults >> i & 1 for i in range(len(FAULT_NAMES))), u_dc, clamp)

    def encode_sample(self, counter: int, omega: float, theta: float, i_d: float,
                      i_q: float, applied: int = 0) -> list[tuple[int, bytes]]:
        """Both feedback frames of one sample, Motion first (the bridge accepts either
        order); ``applied``: the counter of the command applied over the period."""
        return [self.encode_motion(counter, omega, theta),
                self.encode_current(counter, i_d, i_q, applied)]

    # ---- decoding -----------------------------------------------------------------
    def decode(self, arbitration_id: int, data: bytes, *, is_extended_id: bool = False,
               is_remote_frame: bool = False) -> Frame:
        """Decode one received frame; raises UnknownFrameError or FrameLengthError."""
        rx = self._rx.get(arbitration_id)
        if rx is None or is_extended_id or is_remote_frame:
            self._reject(arbitration_id, rx is not None, is_extended_id, is_remote_frame)
        length, decoder = rx
        if len(data) != length:
            raise FrameLengthError(f'{self._by_id[arbitration_id].name} '
                                   f'(0x{arbitration_id:03X}): DLC {len(data)}, '
                                   f'expected {length}')
        if data.__class__ is not bytes and data.__class__ is not bytearray:
            data = bytes(data)          # memoryview, list of ints, ...: as cantools took them
        return decoder(data)

    @staticmethod
    def _reject(arbitration_id: int, known: bool, is_extended_id: bool, is_remote_frame: bool):
        """The errors of decode, in the order it checks them (kept out of its fast path)."""
        if is_extended_id:
            raise UnknownFrameError(f'extended ID 0x{arbitration_id:08X} is not in the protocol')
        if not known:
            raise UnknownFrameError(f'unknown ID 0x{arbitration_id:03X}')
        raise UnknownFrameError(f'remote frame for 0x{arbitration_id:03X} is not used')

    # ---- bus load -----------------------------------------------------------------
    def bus_load(self, bitrate: float, rates: dict[int, float] | None = None,
                 worst_case: bool = True) -> float:
        """Fraction of the bus used by the protocol at ``rates`` (frame ID -> Hz).

        Default rates are the DBC cycle times (1 kHz command and feedback, status at
        100 Hz). ``worst_case`` counts the maximum number of stuff bits.
        """
        if rates is None:
            rates = {i: 1.0 / self.cycle_time(i) for i in self._by_id if self.cycle_time(i)}
        bits = sum(hz * frame_bits(self.length(i), worst_case=worst_case)
                   for i, hz in rates.items())
        return bits / bitrate
