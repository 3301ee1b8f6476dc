#!/usr/bin/env python3
"""Cost of one BNTSMC+FTDO control step, beside same-run baselines.

    .venv/bin/python benchmarks/bench_control_step.py [--calls 20000] [--repeats 15]

Prints the median (over ``repeats`` batches of ``calls`` calls) cost per call of:

* ``Controller.step``  BNTSMCFTDO.step(Measurement, Reference): the scalar path
  the speed_controller node runs once per sample (target <= 5 us);
* bare kernel         bntsmc_ftdo_kernel(x, p, ...) called from Python;
* in compiled loop    the kernel called from an njit loop (what the simulator sees);
* ReferenceShaper.step and PMSM.step (1 ms, 40 RK4 substeps) for scale;

and, measured in the same run, the baselines: an empty Python loop, a Python
float multiply, and a call of a trivial njit function with the kernel's 8
arguments (the fixed cost of entering compiled code from Python). Absolute
times depend on the machine; compare the ratios.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pmsm_control import _jit  # noqa: E402
from pmsm_control._jit import njit  # noqa: E402
from pmsm_control.control.base import Measurement, Reference  # noqa: E402
from pmsm_control.control.bntsmc_ftdo import BNTSMCFTDO, bntsmc_ftdo_kernel  # noqa: E402
from pmsm_control.control.shaper import ReferenceShaper  # noqa: E402
from pmsm_control.model.params import DriveLimits, MotorParams  # noqa: E402
from pmsm_control.model.pmsm import PMSM  # noqa: E402


@njit
def trivial(x, p, a, b, c, d, e, f):
    return a + b, c, d


@njit
def kernel_loop(x, p, n):
    acc = 0.0
    for k in range(n):
        u_d, u_q, d1 = bntsmc_ftdo_kernel(x, p, 0.01, 0.4 + 1e-6 * (k & 7), 62.8, 62.83, 0.0, 0.0)
        acc += u_q
    return acc


def per_call_ns(fn, calls, repeats):
    fn(10)                                     # warm up (compile, caches)
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter_ns()
        fn(calls)
        samples.append((time.perf_counter_ns() - t0) / calls)
    return statistics.median(samples), min(samples)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--calls', type=int, default=20000)
    ap.add_argument('--repeats', type=int, default=15)
    args = ap.parse_args(argv)

    motor, limits = MotorParams(), DriveLimits()
    ctrl = BNTSMCFTDO(None, motor, limits, 1e-3)
    meas = Measurement(0.01, 0.4, 62.8)
    ref = Reference(62.83, 0.0, 0.0)
    ctrl.reset(meas)
    x, p = ctrl.x, ctrl.p
    shaper = ReferenceShaper(0.03, 1e-3)
    plant = PMSM(motor, limits)
    plant.reset(0.0, 0.4, 62.8)

    def empty(n):
        for _ in range(n):
            pass

    def multiply(n):
        a, b = 1.000001, 0.999999
        for _ in range(n):
            a = a * b

    def njit_trivial(n):
        for _ in range(n):
            trivial(x, p, 0.01, 0.4, 62.8, 62.83, 0.0, 0.0)

    def bare_kernel(n):
        for _ in range(n):
            bntsmc_ftdo_kernel(x, p, 0.01, 0.4, 62.8, 62.83, 0.0, 0.0)

    def controller_step(n):
        step = ctrl.step
        for _ in range(n):
            step(meas, ref)

    def compiled_loop(n):
        kernel_loop(x, p, n)

    def shaper_step(n):
        step = shaper.step
        for _ in range(n):
            step(62.83)

    def plant_step(n):
        step = plant.step
        for _ in range(n):
            step(0.0, 80.8, 0.5, 1e-3)

    rows = [
        ('baseline: empty Python loop iteration', empty),
        ('baseline: Python float multiply', multiply),
        ('baseline: trivial njit call, 8 args', njit_trivial),
        ('bare kernel bntsmc_ftdo_kernel', bare_kernel),
        ('BNTSMCFTDO.step (node path)', controller_step),
        ('kernel inside a compiled loop', compiled_loop),
        ('ReferenceShaper.step', shaper_step),
        ('PMSM.step, h = 1 ms (40 RK4 substeps)', plant_step),
    ]
    print(f'numba JIT: {"on" if _jit.JIT_ENABLED else "OFF (PMSM_NO_JIT=1)"}; '
          f'{args.repeats} batches x {args.calls} calls; ns per call (loop overhead included)')
    print(f'{"":42s} {"median":>10s} {"best":>10s}')
    results = {}
    for label, fn in rows:
        med, best = per_call_ns(fn, args.calls, args.repeats)
        results[label] = med
        print(f'{label:42s} {med:10.1f} {best:10.1f}')
    step = results['BNTSMCFTDO.step (node path)']
    print(f'\nController.step: {step / 1000:.2f} us (target <= 5 us); '
          f'{step / results["baseline: trivial njit call, 8 args"]:.1f}x a trivial njit call, '
          f'{step / results["baseline: Python float multiply"]:.0f}x a Python multiply')
    return 0


if __name__ == '__main__':
    sys.exit(main())
