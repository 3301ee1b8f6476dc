"""Nonlinear disturbance observer of the mechanical equation, after W.-H. Chen.

W.-H. Chen, "Disturbance observer based control for nonlinear systems",
IEEE/ASME Trans. Mechatronics 9(4), 706-710, 2004, eqs. (3)-(5): for
dx/dt = f(x) + g1(x) u + g2(x) d the observer

    dz/dt = -l(x) g2(x) z - l(x) [g2(x) p(x) + f(x) + g1(x) u],   d_hat = z + p(x),

with l(x) = dp/dx, has the error dynamics de/dt = -l(x) g2(x) e for a constant d.

Applied to the speed equation in the paper's form, eq. (5) with x2 = n_p Phi i_q / J:

    d omega/dt = a i_q + d1,   a = n_p Phi / J,   d1 = -T_L/J - B omega/J

(f = 0, g1 u = a i_q, g2 = 1, d = d1) with p(omega) = l omega, l constant:

    dz/dt = -l z - l (l omega + a i_q),   d1_hat = z + l omega,   de/dt = -l e.

So d1_hat follows d1 through a first-order lag of bandwidth l [1/s], and it is
driven by the *measured* i_q, so a current or voltage limit cannot wind it up.
The kernels below are written for any scalar channel dy/dt = known + d (the
known part is a i_q above; bc_ndo.py also runs one on the q-axis current
equation, where the known part is f(x) + b u_q of eq. 5):

    dz/dt = -l z - l (l y + known),   d_hat = z + l y.

Discretised exactly for y and the known part held over the observer's period T:
z <- phi z - (1 - phi)(l y + known), phi = exp(-l T). l = 0 switches the
observer off (d_hat = 0).
"""
from __future__ import annotations

import math

from pmsm_control._jit import njit

# parameter block: l [1/s], phi = exp(-l T)
NDO_L, NDO_PHI = range(2)
NDO_BLOCK = 2


def pack_ndo(l: float, T: float) -> list[float]:
    """Parameter block for observer gain l [1/s] and observer period T [s]."""
    return [l, math.exp(-l * T)]


def ndo_initial_z(l: float, y: float, d: float) -> float:
    """Observer state that starts the estimate at d_hat = d for output y."""
    return d - l * y


@njit
def ndo_estimate(x, xo, p, po, y):
    """d_hat = z + l y from the state x[xo]."""
    return x[xo] + p[po + NDO_L] * y


@njit
def ndo_update(x, xo, p, po, y, known):
    """Advance z = x[xo] by one observer period with y and the known rate held."""
    l = p[po + NDO_L]
    phi = p[po + NDO_PHI]
    x[xo] = phi * x[xo] - (1.0 - phi) * (l * y + known)
