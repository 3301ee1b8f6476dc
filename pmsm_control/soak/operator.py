"""The soak's operator-input faults, each in a process of its own (so that their load
is not the soak's): a setpoint flood or a parameter storm.

    python -m pmsm_control.soak.operator flood --rate 10000 --duration 1.5 --seed 1 --out r.json
    python -m pmsm_control.soak.operator storm --rate 100 --duration 2 --seed 1 \\
        --params-file speed_controller.yaml --out r.json

flood: /speed_ref at ``rate`` messages per second, the values NaN, +-inf, +-1e300 and
-0.0 in a seeded random order. storm: /speed_controller/set_parameters_atomically at
``rate`` sets per second, each either valid (1-3 live parameters moved within a
reasonable range of their values in the params file) or invalid (a valid part plus
one value the node must refuse: an even exponent, p/q out of (1, 2), NaN, a
negative gain, i_max above i_trip, a read-only parameter, a wrong type, a state
timeout below two periods, an unknown law); at the end every parameter it touched is
set back to the file's value. The result file says what was sent and answered; an
invalid set that was accepted is listed.
"""
from __future__ import annotations

import argparse
import json
import math
import random
import sys
import time
from pathlib import Path

from pmsm_control.node_params import flatten

FLOOD_VALUES = (math.nan, math.inf, -math.inf, 1e300, -1e300, -0.0)


def valid_change(name: str, nominal, rng: random.Random):
    """A value the node must accept for ``name`` (its nominal value moved a little)."""
    if name == 'shaper.tau':
        return rng.uniform(0.02, 0.05)
    if name == 'speed_limit':
        return rng.uniform(100.0, 125.0)
    if name == 'transfer_tau':
        return rng.uniform(0.01, 0.05)
    return float(nominal) * rng.uniform(0.9, 1.1)


def storm_sets(nominal: dict, rng: random.Random):
    """Endless (parameters, valid) pairs."""
    movable = [n for n in ('shaper.tau', 'speed_limit', 'transfer_tau', 'ftdo.lambda0',
                           'ftdo.lambda1', 'ftdo.lambda2', 'ftdo.L1') if n in nominal]
    Ts = float(nominal['control_period'])
    invalid = [('bntsmc.p1', 6), ('bntsmc.q1', 9), ('shaper.tau', math.nan),
               ('speed_limit', -1.0), ('limits.i_max', float(nominal['limits.i_trip']) + 5.0),
               ('control_period', Ts * 2), ('speed_limit', 'fast'), ('ftdo.lambda0', -5.0),
               ('state_timeout', Ts), ('controller', 'no_such_law'), ('bntsmc.k1', math.inf)]
    while True:
        names = rng.sample(movable, rng.randint(1, 3))
        params = {n: valid_change(n, nominal[n], rng) for n in names}
        if rng.random() < 0.5:
            yield params, True
        else:
            bad_name, bad = rng.choice(invalid)
            params.pop(bad_name, None)
            params[bad_name] = bad
            yield params, False


def _ros_param(name, value):
    from rclpy.parameter import Parameter
    return Parameter(name, value=value).to_parameter_msg()


def flood(node, args) -> dict:
    from std_msgs.msg import Float64

    from pmsm_control.nodes.ros_msgs import SETPOINT_QOS
    pub = node.create_publisher(Float64, '/speed_ref', SETPOINT_QOS)
    _wait(lambda: pub.get_subscription_count() >= 1, 20.0)
    rng = random.Random(args.seed)
    values = [rng.choice(FLOOD_VALUES) for _ in range(997)]
    msg = Float64()
    t0 = time.monotonic()
    t_end, sent = t0 + args.duration, 0
    while True:
        now = time.monotonic()
        if now >= t_end:
            break
        due = int((now - t0) * args.rate) + 1
        while sent < due:
            msg.data = values[sent % len(values)]
            pub.publish(msg)
            sent += 1
    t1 = time.monotonic()
    return {'sent': sent, 'rate_hz': sent / (t1 - t0), 't_start': t0, 't_end': t1}


def storm(node, args) -> dict:
    import yaml
    from rcl_interfaces.srv import SetParametersAtomically
    doc = yaml.safe_load(Path(args.params_file).read_text())
    nominal = flatten(doc['speed_controller']['ros__parameters'])
    client = node.create_client(SetParametersAtomically,
                                '/speed_controller/set_parameters_atomically')
    if not client.wait_for_service(timeout_sec=20.0):
        return {'error': 'no /speed_controller/set_parameters_atomically'}
    rng = random.Random(args.seed)
    sets = storm_sets(nominal, rng)
    pending, results, touched = [], [], set()
    t0 = time.monotonic()
    t_end, n = t0 + args.duration, 0
    import rclpy
    while time.monotonic() < t_end:
        if time.monotonic() >= t0 + n / args.rate:
            params, valid = next(sets)
            touched.update(params)
            req = SetParametersAtomically.Request(
                parameters=[_ros_param(k, v) for k, v in params.items()])
            pending.append((client.call_async(req), params, valid, time.monotonic()))
            n += 1
        rclpy.spin_once(node, timeout_sec=0.001)
    t1 = time.monotonic()
    deadline = t1 + 2.0            # answers still on their way; a dead node gives none
    while any(not f.done() for f, *_ in pending) and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.01)
    for fut, params, valid, _ in pending:
        ok = fut.result().result.successful if fut.done() else None
        results.append((params, valid, ok, fut.result().result.reason if fut.done() else ''))
    # back to the file's values (those that exist there), and that must be accepted
    back = {k: nominal[k] for k in touched if k in nominal}
    fut = client.call_async(SetParametersAtomically.Request(
        parameters=[_ros_param(k, v) for k, v in back.items()]))
    rclpy.spin_until_future_complete(node, fut, timeout_sec=5.0)
    restored = bool(fut.done() and fut.result().result.successful)

    def count(valid, ok):
        return sum(1 for _, v, o, _ in results if v == valid and o == ok)
    bad_accepted = [{k: repr(v) for k, v in p.items()} for p, v, o, _ in results if not v and o]
    return {'sent': n, 'rate_hz': n / (t1 - t0), 't_start': t0, 't_end': t1,
            'valid_accepted': count(True, True), 'valid_rejected': count(True, False),
            'invalid_rejected': count(False, False), 'invalid_accepted': len(bad_accepted),
            'unanswered': sum(1 for r in results if r[2] is None),
            'invalid_accepted_sets': bad_accepted[:10], 'restored': restored,
            'valid_rejected_reasons': sorted({r for _, v, o, r in results if v and o is False})[:5]}


def _wait(cond, timeout):
    deadline = time.monotonic() + timeout
    while not cond() and time.monotonic() < deadline:
        time.sleep(0.01)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog='soak-operator')
    p.add_argument('what', choices=('flood', 'storm'))
    p.add_argument('--rate', type=float, required=True)
    p.add_argument('--duration', type=float, required=True)
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--params-file')
    p.add_argument('--out', type=Path, required=True)
    args = p.parse_args(argv)
    import rclpy
    rclpy.init()
    node = rclpy.create_node(f'soak_{args.what}')
    try:
        res = flood(node, args) if args.what == 'flood' else storm(node, args)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    args.out.write_text(json.dumps(res, indent=1) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
