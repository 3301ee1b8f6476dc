"""Signed fractional power and sign (control/power.py)."""
import math

import numpy as np
import pytest

from pmsm_control import _jit
from pmsm_control.control.power import clamp, sgn, spow


def test_kernels_are_compiled_by_default():
    if _jit.JIT_ENABLED:
        assert hasattr(spow, 'py_func') and hasattr(sgn, 'py_func')


@pytest.mark.parametrize('p, q', [(7, 5), (5, 3), (9, 7), (3, 1), (1, 3), (2, 3)])
def test_signed_power_is_the_real_odd_root(p, q):
    a = p / q
    for e in (-1e3, -8.0, -1.0, -0.3, -1e-9, 1e-9, 0.3, 1.0, 8.0, 1e3):
        v = spow(e, a)
        assert not math.isnan(v)
        assert v == pytest.approx(math.copysign(abs(e) ** a, e), rel=1e-14)
        assert spow(-e, a) == -v                       # odd function


def test_signed_power_known_values_and_zero():
    assert spow(-32.0, 1 / 5) == pytest.approx(-2.0, rel=1e-14)
    assert spow(-8.0, 1 / 3) == pytest.approx(-2.0, rel=1e-14)
    assert spow(-1.0, 7 / 5) == -1.0
    for a in (0.5, 2 / 3, 7 / 5):
        assert spow(0.0, a) == 0.0
        assert spow(-0.0, a) == 0.0


def test_no_nan_over_a_dense_range_of_negative_bases():
    es = np.linspace(-50.0, 50.0, 2001)
    vs = np.array([spow(float(e), 7 / 5) for e in es])
    assert np.all(np.isfinite(vs))
    assert np.all(np.diff(vs) > 0)                     # strictly increasing
    assert np.all(np.sign(vs) == np.sign(es))


def test_nan_propagates_instead_of_looking_like_zero_error():
    assert math.isnan(spow(math.nan, 1.4))
    assert math.isnan(sgn(math.nan))


def test_sgn_and_clamp():
    assert (sgn(-3.0), sgn(0.0), sgn(2e-300)) == (-1.0, 0.0, 1.0)
    assert (clamp(5.0, -1.0, 1.0), clamp(-5.0, -1.0, 1.0), clamp(0.2, -1.0, 1.0)) == (1.0, -1.0, 0.2)
