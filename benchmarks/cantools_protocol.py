#!/usr/bin/env python3
"""Baseline for bench_can.py: DriveProtocol as it was before the compiled codec.

``CantoolsProtocol`` encodes and decodes with cantools' ``Message.encode`` /
``decode`` (after the same range, clamp, counter and theta checks), which is
what drive_can/protocol.py did up to the codec of drive_can/codec.py. It gives
the same bytes and values (test/test_can_codec.py checks the codec against
cantools); only the cost differs. Benchmark code, not used by the package.

Run as a script, it is drive_bridge with this protocol (bench_can.py section 4
starts it in place of the installed drive_bridge for the bridge CPU baseline):

    python benchmarks/cantools_protocol.py --ros-args -p interface:=remote ...
"""
from __future__ import annotations

import math
import sys

from pmsm_control.drive_can import protocol as P
from pmsm_control.drive_interface import FAULT_NAMES, DriveState


class CantoolsProtocol(P.DriveProtocol):
    """DriveProtocol with cantools' encode/decode on the hot path (the former code)."""

    def _value(self, message: str, signal: str, value: float, clamp: bool) -> float:
        value = float(value)
        if not math.isfinite(value):
            raise P.SignalRangeError(f'{message}.{signal}: not finite ({value!r})')
        lo, hi = self._range[(message, signal)]
        if lo <= value <= hi:
            return value
        if clamp:
            return min(max(value, lo), hi)
        raise P.SignalRangeError(f'{message}.{signal}: {value:g} outside [{lo:g}, {hi:g}]')

    def _encode(self, name: str, values: dict) -> tuple[int, bytes]:
        msg = self._msg[name]
        return msg.frame_id, msg.encode(values, scaling=True, strict=True)

    def encode_command(self, counter, answers, u_d, u_q, enable, *, clamp=False):
        n = 'DriveCommand'
        return self._encode(n, {
            'counter': self._counter(n, counter), 'answers': self._counter(n, answers),
            'u_d': self._value(n, 'u_d', u_d, clamp), 'u_q': self._value(n, 'u_q', u_q, clamp),
            'enable': 1 if enable else 0})

    def encode_motion(self, counter, omega, theta, *, clamp=True):
        n = 'DriveFeedbackMotion'
        theta = float(theta)
        if not math.isfinite(theta):
            raise P.SignalRangeError(f'{n}.theta: not finite ({theta!r})')
        raw = round((theta % (2.0 * math.pi)) / self.theta_lsb) % self._theta_steps
        return self._encode(n, {'counter': self._counter(n, counter),
                                'omega': self._value(n, 'omega', omega, clamp),
                                'theta': raw * self.theta_lsb})

    def encode_current(self, counter, i_d, i_q, applied=0, *, clamp=True):
        n = 'DriveFeedbackCurrent'
        return self._encode(n, {'counter': self._counter(n, counter),
                                'i_d': self._value(n, 'i_d', i_d, clamp),
                                'i_q': self._value(n, 'i_q', i_q, clamp),
                                'applied': self._counter(n, applied)})

    def encode_status(self, counter, state, faults, u_dc, *, clamp=True):
        n = 'DriveStatus'
        if state not in set(DriveState):
            raise P.SignalRangeError(f'{n}.state: must be a DriveState, got {state!r}')
        values = {'counter': self._counter(n, counter), 'state': state,
                  'u_dc': self._value(n, 'u_dc', u_dc, clamp)}
        for i, name in enumerate(FAULT_NAMES):
            values[f'fault_{name}'] = faults >> i & 1
        return self._encode(n, values)

    def decode(self, arbitration_id, data, *, is_extended_id=False, is_remote_frame=False):
        if is_extended_id or is_remote_frame or arbitration_id not in self._by_id:
            return super().decode(arbitration_id, data, is_extended_id=is_extended_id,
                                  is_remote_frame=is_remote_frame)      # raises
        msg = self._by_id[arbitration_id]
        if len(data) != msg.length:
            raise P.FrameLengthError(f'{msg.name} (0x{arbitration_id:03X}): DLC {len(data)}, '
                                     f'expected {msg.length}')
        v = msg.decode(bytes(data), decode_choices=False, scaling=True)
        if arbitration_id == self.command_id:
            return P.Command(v['counter'], v['answers'], v['u_d'], v['u_q'], bool(v['enable']))
        if arbitration_id == self.motion_id:
            return P.Motion(v['counter'], v['omega'], v['theta'])
        if arbitration_id == self.current_id:
            return P.Current(v['counter'], v['i_d'], v['i_q'], v['applied'])
        faults = 0
        for i, name in enumerate(FAULT_NAMES):
            faults |= int(v[f'fault_{name}']) << i
        return P.Status(v['counter'], int(v['state']), faults, v['u_dc'])


def main() -> int:
    # drive_bridge imports DriveProtocol by name: replace it before that import.
    P.DriveProtocol = CantoolsProtocol
    from pmsm_control.nodes import drive_bridge
    return drive_bridge.main()


if __name__ == '__main__':
    sys.exit(main())
