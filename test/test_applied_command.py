"""The inverter reports which command it applied; ``delay_compensation: auto`` uses it.

The predictor of control/delay.py assumes one period of delay (``true``). A drive
without delay, or one whose commands sometimes miss their latch, breaks that
assumption; ``auto`` reads the drive's report instead and needs no parameter for
either. Lockstep runs of the real inverter model behind the real loop
(experiments/lockstep_drive.py), seeded, so the figures are exact.
"""
from __future__ import annotations

import numpy as np

from pmsm_control.experiments.lockstep_drive import figures, run

from pmsm_control.control.delay import AppliedDelay
from pmsm_control.model.inverter import Inverter, InverterSettings
from pmsm_control.model.params import load_motor_file
from pmsm_control.config_files import package_config


def inverter(**settings):
    motor, limits = load_motor_file(package_config('motor.yaml'))
    return Inverter(motor, limits, InverterSettings(**settings))


def test_the_inverter_reports_the_command_that_held_most_of_the_period():
    inv = inverter(apply_at='next_pwm')
    inv.command(0.0, 1.0, True, at=0.0, tag=7)
    inv.advance()
    assert inv.applied == 7
    inv.command(0.0, 2.0, True, at=0.55e-3, tag=8)      # 4 of 10 PWM updates: 7 held most
    inv.advance()
    assert inv.applied == 7
    inv.command(0.0, 3.0, True, at=0.45e-3, tag=9)      # 5 of 10: a tie goes to the newer
    inv.advance()
    assert inv.applied == 9
    inv = inverter(apply_at='next_period')              # one period late
    inv.command(0.0, 1.0, True, tag=1)
    inv.advance()
    assert inv.applied == 0                              # nothing yet: the power-on tag
    inv.advance()
    assert inv.applied == 1


def test_a_missed_latch_repeats_the_held_command_and_the_newer_one_wins():
    inv = inverter(apply_at='next_period', latch_miss=1.0)   # every period start misses
    inv.command(0.0, 1.0, True, tag=1)
    inv.advance()                                         # tag 1 due at the next start
    inv.command(0.0, 2.0, True, tag=2)
    inv.advance()                                         # misses 1: the power-on command held
    assert inv.applied == 0 and inv.latch_misses == 1
    inv.command(0.0, 3.0, False, tag=3)                   # a disable is never missed
    assert inv.disable_pending
    inv.advance()
    assert inv.applied == 3 and not inv.gates_on
    # seeded: the same seed misses the same periods
    a, b = (inverter(apply_at='next_period', latch_miss=0.3, latch_miss_seed=5) for _ in (0, 1))
    for inv in (a, b):
        for k in range(200):
            inv.command(0.0, 1.0, True, tag=k % 256)
            inv.advance()
    assert a.latch_misses == b.latch_misses and 30 < a.latch_misses < 90


def test_the_delay_estimate_follows_the_majority_of_reports():
    d = AppliedDelay(window=8)
    assert not d.delayed                                 # no report: no prediction
    for lag in (1, 1, 2, 1, 1, 1, 2, 1):
        d.report(lag)
    assert d.delayed and d.misses == 2
    for _ in range(3):
        d.report(0)
    assert d.delayed                                     # 5 of the last 8 late
    d.report(0)
    assert not d.delayed                                 # 4 of 8: not a majority
    d.report(None)
    d.report(-3)                                         # none, or impossible: ignored
    assert d.reports == 12


def test_auto_on_a_drive_without_delay_is_the_undelayed_loop_where_the_fixed_predictor_is_not():
    """No delay (lockstep, next_pwm): ``true`` predicts a period that does not come and the
    loop rings (i_q ripple 3x, speed error 4x); ``auto`` sees the lag 0 and runs exactly
    the uncompensated loop."""
    auto, fixed, off = (run(m, apply_at='next_pwm')[0] for m in ('auto', 'true', 'false'))
    np.testing.assert_array_equal(auto, off)
    fa, ff = figures(auto), figures(fixed)
    assert not fa['tripped'] and not ff['tripped']
    assert fa['iq_ripple_rms'] < 0.5 * ff['iq_ripple_rms'], (fa, ff)
    assert fa['speed_error_rms'] < 0.5 * ff['speed_error_rms'], (fa, ff)


def test_auto_on_a_delayed_drive_is_the_fixed_predictor():
    auto, fixed = (run(m)[0] for m in ('auto', 'true'))
    np.testing.assert_array_equal(auto, fixed)


def test_with_5_percent_missed_latches_auto_needs_no_parameter():
    """5 % of latches missed, seeded (a command applied twice, its successor a period
    late). Without delay the fixed predictor's assumption is wrong in every period and
    the misses add to it; auto keeps to the undelayed loop. On the delayed drive auto
    is the fixed predictor, misses included (control/delay.py says why)."""
    fa, ff = (figures(run(m, apply_at='next_pwm', latch_miss=0.05, seed=3)[0])
              for m in ('auto', 'true'))
    assert not fa['tripped'] and not ff['tripped']
    assert fa['speed_error_rms'] < 0.7 * ff['speed_error_rms'], (fa, ff)
    assert fa['iq_ripple_rms'] < 0.5 * ff['iq_ripple_rms'], (fa, ff)
    assert fa['speed_error_max'] < 0.5 * ff['speed_error_max'], (fa, ff)
    (auto, inv, loop), (fixed, _, _) = (run(m, latch_miss=0.05, seed=3) for m in ('auto', 'true'))
    np.testing.assert_array_equal(auto, fixed)
    law = loop.law.controller.applied
    assert inv.latch_misses > 40 and law.misses == inv.latch_misses   # every miss seen
