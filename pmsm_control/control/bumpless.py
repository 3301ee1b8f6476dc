"""Bumpless hand-over from one running control law to another (gain change, switch).

A live parameter change builds a *new* controller and shaper off-line; ``BumplessLaw``
swaps them in at the next sample so that the voltage command (u_d, u_q) does not
jump. Two mechanisms, applied together:

1. State transfer. Same controller class: the new controller starts from the old
   state vector (integrators of the sliding surfaces, eqs. 8 and 15; observer
   states z0, z1, z2 of the FTDO, eq. 20), so d1_hat stays continuous. Another
   class: the states mean different things, so it starts from the measured state
   (``Controller.reset(meas)``). The shaper's state [y1, y2, y3] depends on tau;
   the new one is set so that (w, dw, ddw) are exactly those of the old one.
2. Decaying offset. Even with the same state, new gains give a different output.
   At the switch sample k0 both laws are evaluated from the same state and the
   output is the old law's, u_old(k0); from there on
       u(k) = u_new(k) + delta(k),  delta(k0) = u_old(k0) - u_new(k0),
       delta(k+1) = exp(-Ts / transfer_tau) delta(k),
   so the command moves from the old law to the new one with time constant
   transfer_tau, and from then on the new law runs unchanged. The offset acts on the
   new loop as a decaying input disturbance, which its observer/integrators reject.
   The sum is limited to the voltage circle |u| <= V_dc/sqrt(3) like every kernel.

Computation-delay predictor (control/delay.py, ``delay_compensation``): it needs the
command actually in flight, so every command this class puts out (offset included)
is told to the running controller (``Controller.hold``), and a hand-over carries the
command in flight, the last d1_hat and the predictor's model-error estimate to the
new controller whatever its class: they describe the drive, not the law. Switching
``delay_compensation`` itself is an ordinary hand-over (same class, same state).

Restart after a fault (stale state, enable off): nothing continuous to hand over
from; the controller restarts from the measured state and the shaper at the measured
speed, so the new reference starts where the rotor is and there is no kick.
"""
from __future__ import annotations

import math

from pmsm_control.control.base import Controller, Measurement, Reference, Voltage
from pmsm_control.control.shaper import ReferenceShaper
from pmsm_control.model.pmsm import limit_circle as circle

#: an offset smaller than this [V] is dropped (it no longer changes the command)
OFFSET_FLOOR = 1e-9


def transfer_shaper(old: ReferenceShaper, new: ReferenceShaper) -> None:
    """Set ``new``'s state so that its (w, dw, ddw) equal ``old``'s at this sample.

    Lag state [y1, y2, y3] (control/shaper.py): w = y3, dw = (y2 - y3)/tau,
    ddw = (y1 - 2 y2 + y3)/tau^2; inverted with the new tau.
    """
    y1, y2, y3 = (float(v) for v in old.x)
    if old.tau > 0.0:
        w, dw, ddw = y3, (y2 - y3) / old.tau, (y1 - 2.0 * y2 + y3) / old.tau ** 2
    else:  # bypass: state is r everywhere, no derivatives
        w, dw, ddw = y3, 0.0, 0.0
    t = new.tau
    n2 = w + t * dw
    new.x[:] = (2.0 * n2 - w + t * t * ddw, n2, w)


def transfer_state(old: Controller, new: Controller, meas: Measurement) -> None:
    """Start ``new`` from ``old``'s state where the states mean the same, else from meas.

    The predictor's inputs (command in flight, model-error estimate) always carry over;
    its d1 prior too where old has an estimate.
    """
    if type(new) is type(old) and new.x.shape == old.x.shape:
        new.x[:] = old.x
        new.d1_hat = old.d1_hat
    else:
        new.reset(meas)
    new.held = old.held
    new.xd[:] = old.xd
    new.applied.copy_from(old.applied)
    if math.isfinite(old.d1_prior):
        new.d1_prior = old.d1_prior


def limit_circle(u_d: float, u_q: float, u_max: float) -> Voltage:
    """The inverter's circle (model/pmsm.py: scale the vector, keep its direction)."""
    return Voltage(*circle(u_d, u_q, u_max))


class BumplessLaw:
    """The running (controller, shaper) of a sampled loop, replaceable without a bump.

    ``step(meas, r)`` once per sample; ``replace(...)`` queues a new pair, taken over
    at the next ``step``; ``restart(meas)`` after a fault. A queued pair that is
    replaced again before the next sample is simply superseded.
    """

    def __init__(self, controller: Controller, shaper: ReferenceShaper, transfer_tau: float):
        self.controller = controller
        self.shaper = shaper
        self.transfer_tau = float(transfer_tau)
        self.reference = Reference(0.0)
        self.offset = Voltage(0.0, 0.0)
        self._decay = self._decay_factor()
        self._pending: tuple | None = None

    def _decay_factor(self) -> float:
        if self.transfer_tau <= 0.0:
            return 0.0
        return math.exp(-self.controller.Ts / self.transfer_tau)

    @property
    def pending(self) -> bool:
        return self._pending is not None

    @property
    def d1_hat(self) -> float:
        return self.controller.d1_hat

    def replace(self, controller: Controller, shaper: ReferenceShaper, transfer_tau: float) -> None:
        """Queue a new law for the next sample (built and validated by the caller)."""
        self._pending = (controller, shaper, float(transfer_tau))

    def restart(self, meas: Measurement) -> None:
        """Fresh start at the measured state (after a fault); takes any queued law now."""
        if self._pending is not None:
            self.controller, self.shaper, self.transfer_tau = self._pending
            self._pending = None
            self._decay = self._decay_factor()
        self.controller.reset(meas)
        self.shaper.reset(meas.omega)
        self.offset = Voltage(0.0, 0.0)

    def step(self, meas: Measurement, r: float, lag: int | None = None) -> Voltage:
        """One sample: measurement and (already validated) setpoint r [rad/s] in, voltage
        out; ``lag``: the drive's applied report (Controller.report_applied), None: none."""
        self.controller.report_applied(lag)
        if self._pending is not None:
            return self._hand_over(meas, r)
        self.reference = ref = self.shaper.step(r)
        u = self.controller.step(meas, ref)
        d = self.offset
        if d.u_d == 0.0 and d.u_q == 0.0:
            return u
        out = limit_circle(u.u_d + d.u_d, u.u_q + d.u_q, self.controller.limits.u_max)
        self.controller.hold(out)
        self._decay_offset()
        return out

    def _decay_offset(self) -> None:
        a = self._decay
        d = Voltage(self.offset.u_d * a, self.offset.u_q * a)
        if abs(d.u_d) + abs(d.u_q) < OFFSET_FLOOR:
            d = Voltage(0.0, 0.0)
        self.offset = d

    def _hand_over(self, meas: Measurement, r: float) -> Voltage:
        new_c, new_s, tau = self._pending
        self._pending = None
        old_c, old_s = self.controller, self.shaper
        transfer_state(old_c, new_c, meas)      # before old_c steps: same prior state
        transfer_shaper(old_s, new_s)
        # What the old law would have output now (its own offset included).
        u = old_c.step(meas, old_s.step(r))
        u_old = limit_circle(u.u_d + self.offset.u_d, u.u_q + self.offset.u_q,
                             old_c.limits.u_max)
        self.reference = ref = new_s.step(r)
        u_new = new_c.step(meas, ref)
        self.controller, self.shaper, self.transfer_tau = new_c, new_s, tau
        self._decay = self._decay_factor()
        if tau <= 0.0:
            self.offset = Voltage(0.0, 0.0)
            return u_new
        self.offset = Voltage(u_old.u_d - u_new.u_d, u_old.u_q - u_new.u_q)
        out = limit_circle(u_new.u_d + self.offset.u_d, u_new.u_q + self.offset.u_q,
                           new_c.limits.u_max)
        new_c.hold(out)
        self._decay_offset()
        return out
