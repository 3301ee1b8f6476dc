"""fault_bus: a python-can-remote server whose shared virtual bus misbehaves on request.

    python -m pmsm_control.soak.fault_bus --port P --control-port C [--seed S]

The server is python-can-remote's (the same websocket protocol, so every node
connects with ``interface=remote, channel=ws://127.0.0.1:P/`` as to ``python -m
can_remote``); each client's frames go through ``FaultyBus`` on their way into the
one virtual channel, which is where the faults act, so that they cost no extra hop:

| fault | what the bus does |
|---|---|
| ``drop`` p, targets | a frame of the targets (``feedback``: motion, current and status frames; ``command``; ``both``) is lost with probability p |
| ``duplicate`` p | ... sent twice |
| ``delay`` seconds | ... delivered that much later (order kept) |
| ``reorder`` p | ... held back and delivered after the next frame of the same ID |
| ``corrupt`` fraction | extra frames at that fraction of the bus traffic: random IDs with random DLC and payload, and the protocol's own IDs with a wrong DLC |
| ``babble`` id | a node sending frame ``id`` at the full load of the bus (bitrate / bits of an 8-byte frame): arbitration lets no frame with a higher ID through while it lasts |
| ``bus_off`` | the controller's CAN controller (the client that sends DriveCommand) is bus-off: it gets one bus-off error frame, nothing it sends reaches the bus and nothing reaches it |

Random payloads are sent on IDs other than the protocol's: a well-formed frame with
a protocol ID and a random payload is a masquerade the protocol cannot tell from the
real sender (the DBC carries a rolling counter but no end-to-end checksum), which
classical CAN does not protect against either.

The control port (``multiprocessing.connection`` on 127.0.0.1, key from the
environment variable ``PMSM_FAULT_BUS_KEY``) takes ``('set', fault, params)``,
``('clear', fault)``, ``('clear_all',)`` and ``('stats',)`` and answers each with a
dict. A restarted server starts without faults. Loopback only.
"""
from __future__ import annotations

import argparse
import heapq
import itertools
import os
import random
import sys
import threading
import time
from multiprocessing.connection import Listener

import can
from can_remote.protocol import RemoteProtocolBase  # noqa: F401 - the protocol the clients speak
from can_remote.server import ClientRequestHandler, RemoteServer, RemoteServerProtocol
from can_remote.websocket import WebSocket, get_accept_key

from pmsm_control.drive_can.bus import BUS_OFF_FLAG
from pmsm_control.drive_can.bus_load import frame_bits
from pmsm_control.drive_can.protocol import DriveProtocol

KEY_ENV = 'PMSM_FAULT_BUS_KEY'
TARGETS = ('feedback', 'command', 'both')
FAULTS = ('drop', 'duplicate', 'delay', 'reorder', 'corrupt', 'babble', 'bus_off')
REORDER_HOLD = 0.05          # s a held frame waits for the next one of its ID at most


class FaultState:
    """The faults in force and what they did; shared by every client's bus."""

    def __init__(self, seed: int, bitrate: int = 1_000_000):
        proto = DriveProtocol()
        self.command_ids = {proto.command_id}
        self.feedback_ids = {proto.motion_id, proto.current_id, proto.status_id}
        self.lengths = {i: proto.length(i) for i in self.command_ids | self.feedback_ids}
        self.full_load_fps = bitrate / frame_bits(8)
        self.rng = random.Random(seed)
        self.lock = threading.Lock()
        self.active: dict[str, dict] = {}
        self.count = dict.fromkeys(('frames', 'dropped', 'duplicated', 'delayed', 'reordered',
                                    'corrupt_sent', 'babble_sent', 'blocked_by_babble',
                                    'bus_off_dropped', 'bus_off_frames'), 0)
        self._window: list[float] = []      # send times of the last second (traffic rate)
        self.bus_off_epoch = 0              # +1 per bus-off event

    def targeted(self, fault: str, arb_id: int) -> dict | None:
        p = self.active.get(fault)
        if p is None:
            return None
        t = p.get('targets', 'both')
        hit = (arb_id in self.feedback_ids and t in ('feedback', 'both')) or \
              (arb_id in self.command_ids and t in ('command', 'both'))
        return p if hit else None

    def traffic_fps(self) -> float:
        now = time.monotonic()
        with self.lock:
            self._window = [t for t in self._window if now - t < 1.0]
            return float(len(self._window))

    def note_frame(self) -> None:
        with self.lock:
            self.count['frames'] += 1
            self._window.append(time.monotonic())
            if len(self._window) > 50_000:
                del self._window[:25_000]

    def set(self, fault: str, params: dict) -> None:
        if fault not in FAULTS:
            raise ValueError(f'unknown fault {fault!r} (known: {", ".join(FAULTS)})')
        with self.lock:
            if fault == 'bus_off' and 'bus_off' not in self.active:
                self.bus_off_epoch += 1
            self.active[fault] = dict(params)

    def clear(self, fault: str | None = None) -> None:
        with self.lock:
            if fault is None:
                self.active.clear()
            else:
                self.active.pop(fault, None)


class Scheduler:
    """Frames to send later (delay, reorder's time-out), from one thread, in time order."""

    def __init__(self):
        self._heap: list = []
        self._seq = itertools.count()
        self._cv = threading.Condition()
        threading.Thread(target=self._run, name='scheduler', daemon=True).start()

    def at(self, due: float, fn) -> None:
        with self._cv:
            heapq.heappush(self._heap, (due, next(self._seq), fn))
            self._cv.notify()

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._heap or self._heap[0][0] > time.monotonic():
                    wait = self._heap[0][0] - time.monotonic() if self._heap else None
                    self._cv.wait(wait)
                _, _, fn = heapq.heappop(self._heap)
            try:
                fn()
            except Exception:  # noqa: BLE001 - a client gone meanwhile: the frame is lost
                pass


class FaultyBus:
    """One client's virtual bus, with the faults of ``FaultState`` on its frames."""

    def __init__(self, inner: can.BusABC, state: FaultState, scheduler: Scheduler):
        self.inner = inner
        self.state = state
        self.scheduler = scheduler
        self.channel_info = inner.channel_info
        self.is_controller = False          # it has sent a DriveCommand frame
        self._told_epoch = 0                # the bus-off event it has been told of
        self._held: dict[int, can.Message] = {}
        self._held_lock = threading.Lock()

    # client -> bus ------------------------------------------------------------------
    def send(self, msg: can.Message, timeout=None) -> None:
        st = self.state
        arb = msg.arbitration_id
        if arb in st.command_ids and not msg.is_error_frame:
            self.is_controller = True
        st.note_frame()
        with st.lock:
            if self._bus_off():
                st.count['bus_off_dropped'] += 1
                return
            babble = st.active.get('babble')
            if babble is not None and arb > babble['id']:
                st.count['blocked_by_babble'] += 1
                return
            drop = st.targeted('drop', arb)
            if drop and st.rng.random() < drop['p']:
                st.count['dropped'] += 1
                return
            dup = st.targeted('duplicate', arb)
            copies = 2 if dup and st.rng.random() < dup['p'] else 1
            if copies == 2:
                st.count['duplicated'] += 1
            delay = st.targeted('delay', arb)
            reorder = st.targeted('reorder', arb)
            # a frame that finds one held for its ID overtakes it (the swap), never waits
            hold = bool(reorder) and arb not in self._held and st.rng.random() < reorder['p']
        for _ in range(copies):
            if delay:
                st.count['delayed'] += 1
                self.scheduler.at(time.monotonic() + delay['seconds'],
                                  lambda m=msg: self._put(m))
            elif hold:
                self._hold(msg)
                hold = False
            else:
                self._put(msg)

    def _put(self, msg: can.Message) -> None:
        """Onto the channel; a frame held back for reordering goes right after it."""
        self.inner.send(msg)
        with self._held_lock:
            held = self._held.pop(msg.arbitration_id, None)
        if held is not None:
            self.state.count['reordered'] += 1
            self.inner.send(held)

    def _hold(self, msg: can.Message) -> None:
        with self._held_lock:
            self._held[msg.arbitration_id] = msg

        def flush(m=msg):
            with self._held_lock:
                if self._held.get(m.arbitration_id) is m:
                    del self._held[m.arbitration_id]
                else:
                    return
            self.inner.send(m)
        self.scheduler.at(time.monotonic() + REORDER_HOLD, flush)

    # bus -> client ------------------------------------------------------------------
    def _bus_off(self) -> bool:
        return self.is_controller and 'bus_off' in self.state.active

    def recv(self, timeout=None) -> can.Message | None:
        st = self.state
        msg = None if self._bus_off() else self.inner.recv(timeout)
        if self._bus_off():          # also when it began during the wait
            if self._told_epoch != st.bus_off_epoch:
                self._told_epoch = st.bus_off_epoch
                st.count['bus_off_frames'] += 1
                return can.Message(arbitration_id=BUS_OFF_FLAG, is_error_frame=True,
                                   dlc=8, data=bytes(8), timestamp=time.time())
            later = self.inner.recv(timeout)   # lost while bus-off, kept if it ended
            return None if self._bus_off() else later
        return msg

    def send_periodic(self, *args, **kwargs):
        return self.inner.send_periodic(*args, **kwargs)

    def shutdown(self) -> None:
        self.inner.shutdown()


class Injector:
    """The extra traffic of ``corrupt`` and ``babble``, from a bus of its own."""

    def __init__(self, state: FaultState, config: dict):
        self.state = state
        self.bus = can.interface.Bus(**config)
        threading.Thread(target=self._run, name='injector', daemon=True).start()

    def _frame(self) -> can.Message:
        st, rng = self.state, self.state.rng
        protocol_ids = sorted(st.lengths)
        if rng.random() < 0.5:
            arb = rng.choice(protocol_ids)          # a protocol ID with a wrong DLC
            dlc = rng.choice([n for n in range(9) if n != st.lengths[arb]])
        else:
            arb = rng.randrange(0x800)                 # another ID: random DLC and payload
            while arb in st.lengths:
                arb = rng.randrange(0x800)
            dlc = rng.randrange(9)
        return can.Message(arbitration_id=arb, is_extended_id=False, dlc=dlc,
                           data=bytes(rng.randrange(256) for _ in range(dlc)), check=False)

    def _run(self) -> None:
        st = self.state
        next_corrupt = next_babble = time.monotonic()
        while True:
            now = time.monotonic()
            corrupt = st.active.get('corrupt')
            babble = st.active.get('babble')
            if not corrupt and not babble:
                time.sleep(0.005)
                next_corrupt = next_babble = time.monotonic()
                continue
            if corrupt and now >= next_corrupt:
                # traffic of the clients; what this injector sends is not counted in it
                rate = max(corrupt['fraction'] * st.traffic_fps(), 1.0)
                self.bus.send(self._frame())
                st.count['corrupt_sent'] += 1
                next_corrupt = max(next_corrupt + 1.0 / rate, now - 0.1)
            if babble and now >= next_babble:
                # a burst per millisecond keeps the full-load rate without a sleep per frame
                burst = max(1, int(st.full_load_fps * 0.001))
                msg = can.Message(arbitration_id=babble['id'], is_extended_id=False, dlc=8,
                                  data=bytes(8), check=False)
                for _ in range(burst):
                    self.bus.send(msg)
                st.count['babble_sent'] += burst
                next_babble = max(next_babble + burst / st.full_load_fps, now - 0.1)
            wake = min(t for t, on in ((next_corrupt, corrupt), (next_babble, babble)) if on)
            delay = wake - time.monotonic()
            if delay > 0:
                time.sleep(min(delay, 0.005))


class _Protocol(RemoteServerProtocol):
    state: FaultState
    scheduler: Scheduler

    def __init__(self, config, websocket):
        super().__init__(config, websocket)
        self.bus = FaultyBus(self.bus, self.state, self.scheduler)


class _Handler(ClientRequestHandler):
    def start_websocket(self):
        # python-can-remote's handshake (server.py), with our protocol class
        self.send_response(101)
        self.send_header('Upgrade', 'WebSocket')
        self.send_header('Connection', 'Upgrade')
        self.send_header('Sec-WebSocket-Accept', get_accept_key(self.headers['Sec-WebSocket-Key']))
        offered = [p.strip() for p in self.headers.get('Sec-WebSocket-Protocol',
                                                       'can.json.v1').split(',')]
        protocol = 'can.binary+json.v1' if 'can.binary+json.v1' in offered else 'can.json.v1'
        self.send_header('Sec-WebSocket-Protocol', protocol)
        self.end_headers()
        client = _Protocol(self.server.config, WebSocket(None, protocol, sock=self.request))
        self.server.clients.append(client)
        try:
            client.run()
        finally:
            self.server.clients.remove(client)


def serve_control(state: FaultState, port: int, key: bytes) -> None:
    """The control port: one request, one answer, per message."""
    listener = Listener(('127.0.0.1', port), authkey=key)

    def handle(conn):
        with conn:
            while True:
                try:
                    req = conn.recv()
                except (EOFError, OSError):
                    return
                try:
                    op = req[0]
                    if op == 'set':
                        state.set(req[1], req[2])
                    elif op == 'clear':
                        state.clear(req[1])
                    elif op == 'clear_all':
                        state.clear()
                    elif op != 'stats':
                        raise ValueError(f'unknown request {op!r}')
                    with state.lock:
                        ans = {'ok': True, 'active': dict(state.active), **state.count}
                    ans['traffic_fps'] = state.traffic_fps()
                except (ValueError, IndexError, TypeError, KeyError) as exc:
                    ans = {'ok': False, 'error': str(exc)}
                conn.send(ans)

    while True:
        conn = listener.accept()
        threading.Thread(target=handle, args=(conn,), daemon=True).start()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog='fault_bus', description=__doc__.split('\n')[0])
    p.add_argument('--port', type=int, required=True)
    p.add_argument('--control-port', type=int, required=True)
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--channel', default='fault_bus')
    p.add_argument('--bitrate', type=int, default=1_000_000)
    args = p.parse_args(argv)
    key = os.environ.get(KEY_ENV, '').encode()
    if not key:
        print(f'error: {KEY_ENV}: must be set (the control port\'s key)', file=sys.stderr)
        return 2
    state = FaultState(args.seed, args.bitrate)
    config = {'interface': 'virtual', 'channel': args.channel}
    _Protocol.state, _Protocol.scheduler = state, Scheduler()
    Injector(state, config)
    server = RemoteServer('127.0.0.1', args.port, **config)
    server.RequestHandlerClass = _Handler
    threading.Thread(target=serve_control, args=(state, args.control_port, key),
                     daemon=True).start()
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    server.server_close()
    return 0


if __name__ == '__main__':
    sys.exit(main())
