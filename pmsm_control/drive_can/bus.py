"""python-can side of the drive protocol: opening a bus, frames <-> can.Message, errors.

protocol.py speaks ``(arbitration_id, bytes)``; this module turns frames into
python-can messages and opens buses, and link.py (the bridge's reader and watchdog
threads, which own a bus) is the only other module that imports python-can.
Interfaces used by this package:

- ``socketcan``, channel ``can0`` / ``vcan0`` (Linux). The bitrate is a property of
  the kernel interface (``ip link set can0 type can bitrate 1000000``); python-can
  cannot set it, so ``bitrate`` is only checked to be sane here.
- ``virtual``: python-can's in-process bus (tests inside one process).
- ``remote``: python-can-remote, channel ``ws://127.0.0.1:PORT/``; the server is
  ``python -m can_remote -i virtual -c vcan0 -H 127.0.0.1 -p PORT`` and shares one
  bus among processes (this machine has no SocketCAN).

Any other python-can interface name (pcan, kvaser, slcan, ...) is passed through,
except ``udp_multicast``: it is no CAN bus but IP multicast onto every network the
machine is on, which a drive's control traffic must never be (refused, with the
reason).
"""
from __future__ import annotations

import sys
from pathlib import Path

import can

# Error classes of a SocketCAN error frame (linux/can/error.h, in the arbitration ID).
_ERROR_CLASSES = (
    (0x001, 'tx timeout'), (0x002, 'lost arbitration'), (0x004, 'controller problem'),
    (0x008, 'protocol violation'), (0x010, 'transceiver status'), (0x020, 'no ACK'),
    (0x040, 'bus-off'), (0x080, 'bus error'), (0x100, 'controller restarted'),
)
BUS_OFF_FLAG = 0x040
#: python-can interfaces refused outright, with the reason
REFUSED_INTERFACES = {
    'udp_multicast': 'sends every frame as IP multicast onto the network, not onto a CAN bus; '
                     'use socketcan (vcan0) or remote (python-can-remote on 127.0.0.1)',
}


class BusOpenError(RuntimeError):
    """The CAN interface cannot be opened; the message names interface and channel."""


def check_bus_parameters(interface: str, channel: str, bitrate: int,
                         check_exists: bool = True) -> None:
    """Reject parameters that cannot name a bus, before trying to open it.

    ``check_exists=False`` skips the check that a SocketCAN interface exists now (a
    USB adapter may appear later; the caller retries the open).
    """
    where = f'interface={interface!r} channel={channel!r}'
    if interface in REFUSED_INTERFACES:
        raise BusOpenError(f'{where}: refused: {REFUSED_INTERFACES[interface]}')
    if interface not in can.VALID_INTERFACES:
        raise BusOpenError(f'{where}: unknown python-can interface (known: '
                           f'{", ".join(sorted(can.VALID_INTERFACES))})')
    if not channel:
        raise BusOpenError(f'{where}: channel must not be empty')
    if isinstance(bitrate, bool) or not isinstance(bitrate, int) or \
            not 10_000 <= bitrate <= 1_000_000:
        raise BusOpenError(f'{where}: bitrate must be an int in 10000..1000000 bit/s '
                           f'(classical CAN), got {bitrate!r}')
    if interface == 'remote' and not channel.startswith(('ws://', 'wss://')):
        raise BusOpenError(f'{where}: a remote channel is a URL ws://HOST:PORT/')
    if interface == 'socketcan':
        if not sys.platform.startswith('linux'):
            raise BusOpenError(f'{where}: SocketCAN exists on Linux only')
        if check_exists and not Path('/sys/class/net', channel).exists():
            raise BusOpenError(
                f'{where}: no network interface {channel!r} (create it: `sudo ip link add '
                f'dev vcan0 type vcan && sudo ip link set up vcan0`, or for a real '
                f'adapter `sudo ip link set {channel} type can bitrate {bitrate} '
                f'restart-ms 100 && sudo ip link set up {channel}`)')


def open_bus(interface: str, channel: str, bitrate: int = 1_000_000,
             receive_own_messages: bool = False) -> can.BusABC:
    """Open a python-can bus; BusOpenError with the reason if that is not possible."""
    check_bus_parameters(interface, channel, bitrate)
    kwargs = {'interface': interface, 'channel': channel,
              'receive_own_messages': receive_own_messages}
    if interface != 'socketcan':
        kwargs['bitrate'] = bitrate
    try:
        return can.Bus(**kwargs)
    except Exception as exc:  # noqa: BLE001 - each backend raises its own types
        reason = str(exc) or type(exc).__name__
        raise BusOpenError(f'cannot open CAN bus interface={interface!r} '
                           f'channel={channel!r}: {reason}') from exc


def frames_heard(interface: str, channel: str, bitrate: int, ids, seconds: float) -> set[int]:
    """Which of the 11-bit ``ids`` appear on the bus within ``seconds`` (sending
    nothing): the check that no other node already uses an axis's node ID. ``ids``:
    the IDs, or a mapping ID -> data length, where only a frame of that length counts
    (a malformed frame on the ID is not a sender of the protocol: the soak's corrupt
    frames kept a restarted bridge from starting). Opens its own bus; BusOpenError if
    it cannot."""
    import time
    lengths = dict(ids) if isinstance(ids, dict) else {}
    wanted, heard = set(ids), set()
    bus = open_bus(interface, channel, bitrate)
    try:
        deadline = time.monotonic() + seconds
        while heard != wanted:
            left = deadline - time.monotonic()
            if left <= 0:
                break
            msg = bus.recv(min(left, 0.05))
            if msg is not None and not msg.is_error_frame and not msg.is_extended_id and \
                    msg.arbitration_id in wanted and \
                    lengths.get(msg.arbitration_id, msg.dlc) == msg.dlc:
                heard.add(msg.arbitration_id)
    finally:
        close_bus(bus)
    return heard


def close_bus(bus: can.BusABC | None) -> None:
    """Shut a bus down, also one whose far end is gone (never raises)."""
    if bus is None:
        return
    try:
        bus.shutdown()
    except Exception:  # noqa: BLE001 - a dead remote server breaks shutdown()
        sock = getattr(bus, 'socket', None)
        try:
            if sock is not None:
                sock.close()
        except OSError:
            pass
        # Mark it shut down so that BusABC.__del__ does not try (and fail) again.
        bus._is_shutdown = True


def to_message(frame: tuple[int, bytes]) -> can.Message:
    """A python-can Message (11-bit ID, data frame) from protocol.encode_*()."""
    frame_id, data = frame
    return can.Message(arbitration_id=frame_id, data=data, is_extended_id=False,
                       check=False)


def describe_error_frame(msg: can.Message) -> tuple[str, bool]:
    """(text, bus_off) for an error frame, from the SocketCAN error classes."""
    flags = msg.arbitration_id
    names = [name for bit, name in _ERROR_CLASSES if flags & bit]
    return (', '.join(names) or f'error frame 0x{flags:X}'), bool(flags & BUS_OFF_FLAG)

