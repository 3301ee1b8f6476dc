"""Reference shaper 1/(tau s + 1)^3 (control/shaper.py)."""
import math

import numpy as np
import pytest

from pmsm_control.config_errors import ConfigError
from pmsm_control.control.base import Reference
from pmsm_control.control.shaper import ReferenceShaper, ShaperGains


def run(shaper, r, n):
    return np.array([shaper.step(r) for _ in range(n)])


def erlang3(t, tau):
    """Step response of 1/(tau s + 1)^3 and its first two derivatives."""
    a = t / tau
    e = np.exp(-a)
    w = 1.0 - e * (1.0 + a + 0.5 * a * a)
    dw = e * a * a / (2.0 * tau)
    ddw = e * (a - 0.5 * a * a) / tau ** 2
    return w, dw, ddw


@pytest.mark.parametrize('Ts', [1e-4, 1e-3])
def test_exact_zoh_discretisation_matches_the_analytic_step_response(Ts):
    tau, r = 0.03, 62.83
    s = ReferenceShaper(tau, Ts)
    out = run(s, r, int(0.3 / Ts))
    t = np.arange(len(out)) * Ts                      # output k is the value at t_k
    w, dw, ddw = erlang3(t, tau)
    assert np.max(np.abs(out[:, 0] - r * w)) < 1e-10 * r
    assert np.max(np.abs(out[:, 1] - r * dw)) < 1e-9 * r / tau
    assert np.max(np.abs(out[:, 2] - r * ddw)) < 1e-8 * r / tau ** 2


def test_derivatives_are_consistent_with_finite_differences():
    Ts, tau = 1e-4, 0.03
    s = ReferenceShaper(tau, Ts)
    r = np.concatenate([np.full(2000, 50.0), np.full(2000, -20.0)])
    out = np.array([s.step(v) for v in r])
    fd1 = (out[2:, 0] - out[:-2, 0]) / (2 * Ts)
    fd2 = (out[2:, 1] - out[:-2, 1]) / (2 * Ts)
    # central differences are O(Ts^2 w'''); w''' is bounded by ~|dr|/tau^3
    assert np.max(np.abs(fd1 - out[1:-1, 1])) < 1e-3 * np.max(np.abs(out[:, 1]))
    inner = np.ones(len(fd2), bool)
    inner[[1998, 1999]] = False                        # the kink of w''' at the setpoint step
    assert np.max(np.abs(fd2 - out[1:-1, 2])[inner]) < 1e-2 * np.max(np.abs(out[:, 2]))


def test_steady_state_is_exact():
    s = ReferenceShaper(0.03, 1e-4)
    s.reset(104.72)
    for _ in range(100):
        assert s.step(104.72) == Reference(104.72, 0.0, 0.0)
    s.reset()
    out = run(s, 10.0, 20000)                         # 2 s = 67 tau
    assert out[-1, 0] == pytest.approx(10.0, abs=1e-12)
    assert abs(out[-1, 1]) < 1e-9 and abs(out[-1, 2]) < 1e-9   # rounding of y2 - y3 only


def test_reference_is_strictly_causal_and_smooth_at_a_step():
    s = ReferenceShaper(0.03, 1e-4)
    first = s.step(100.0)
    assert first == Reference(0.0, 0.0, 0.0)           # value at t_k, before r_k acts
    second = s.step(100.0)
    assert 0 < second.w < 1e-5 and 0 < second.dw < 1e-1 and 0 < second.ddw


def test_tau_zero_bypasses():
    s = ReferenceShaper(0.0, 1e-3)
    assert s.step(7.0) == Reference(7.0, 0.0, 0.0)


@pytest.mark.parametrize('tau', [-0.01, math.nan, 'fast', True, 100.0])
def test_bad_tau_names_the_key(tau):
    with pytest.raises(ConfigError) as exc:
        ShaperGains(tau=tau).validate('shaper')
    assert exc.value.key == 'shaper.tau'


def test_bad_period():
    with pytest.raises(ValueError):
        ReferenceShaper(0.03, 0.0)
