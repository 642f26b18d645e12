"""The right-hand side of a rig loop, or of an ideal loop, on a batch of members, in place.

A Monte Carlo study integrates thousands of rig loops (:func:`bbtool.loops.rig.rig_loop`)
with RK4 on the 1 ms noise grid (:mod:`bbtool.sim.fixed_step`): 32,000 right-hand
sides for 8 s.  Evaluated block by block through :class:`bbtool.sim.fused.EvaluationPlan`
each one allocates a few dozen arrays of the batch's size, gathers the blocks' inputs
by matrix products and stacks their outputs; here the same equations are evaluated
with in-place ufuncs on buffers allocated once, the per-member constants of the plant
computed once, and every schedule (nominal, gains, entries of A(t), b(t)) read once
per stage at the stage's scalar time:

* sensor: r_m = r + n (:func:`bbtool.loops.rig.sensor_block`);
* control law (:func:`bbtool.loops.blocks.state_feedback_block`, or with integral action
  :func:`bbtool.design.integral.integral_feedback_block`): tau = tau* - k^T (x - x*) [- k_I z],
  x the state with r_m for r (state feedback) or the observer's estimate;
* actuator (:func:`bbtool.loops.rig.actuator_block`): tau_sat = clip(tau, +-tau_max),
  tau_applied = tau_sat + d;
* plant, eq. (2) (:func:`bbtool.paper.model.state_derivative`) with the member's m, R, J, J_B, g:
  r'' = (m r theta_dot^2 - m g sin theta) / (m + J_B/R^2),
  theta'' = (tau_applied - 2 m r r_dot theta_dot - m g r cos theta) / (m r^2 + J + J_B);
* observer of section 4.2 (:func:`bbtool.loops.blocks.observer_block`) on r_m and tau_sat;
* integrator z' = r_m - r*.

The ideal loops of :mod:`bbtool.loops.diagram` (state and output feedback, the design plant,
no noise, no disturbance, no actuator limit) are the same equations without the sensor
noise, the limit and the disturbance: their design is a :class:`bbtool.design.loop.LoopDesign`
without ``rig`` (``loop.design``), and
:func:`batch_rhs` gives :func:`bbtool.sim.batch.simulate_batch` their in-place
right-hand side.

It restates those blocks for speed only: :meth:`RigRHS.agrees` compares it with the
loop's own blocks (the fused plan) at random states, inputs and times, and
:func:`bbtool.sim.fixed_step.simulate_on_grid` and :func:`batch_rhs` use it only when
they agree to 1e-12.
"""

from __future__ import annotations

import numpy as np

__all__ = ["RigRHS", "batch_rhs"]

_PLANT_KEYS = ("m", "R", "J", "J_B", "g")
_WORK_ROWS = 5  # scratch rows of the batch's width
_HALF, _ONE, _TWO = np.asarray(0.5), np.asarray(1.0), np.asarray(2.0)


class RigRHS:
    """dx/dt of a rig loop for a batch: ``rhs(t, Y, u, out)`` with Y, out (nstates, B).

    Parameters
    ----------
    design : bbtool.design.loop.LoopDesign
        What the loop was built from (``loop.design``); with ``rig`` None, an ideal loop
        (no inputs, no actuator limit).
    params : dict
        The loop's parameters: the plant's ``m, R, J, J_B, g`` [SI units], floats or
        arrays of shape (B,) (one plant per member).
    nb : int
        Batch size B.
    """

    def __init__(self, design, params: dict, nb: int) -> None:
        from ..paper.ltv import linearization_schedule

        self.design = design
        self.exogenous = design.rig is not None  # the rig's inputs r_noise, tau_dist
        self.output_feedback = design.controller == "output"
        self.with_integral = design.integral is not None
        self.nstates = 4 + (4 if self.output_feedback else 0) + (1 if self.with_integral else 0)
        self.nominal_table = design.nominal.schedule
        self.gains = (design.integral if self.with_integral else design.feedback).schedule
        if self.output_feedback:
            self.observer_gains = design.observer.schedule
            self.entries = linearization_schedule(design.observer.nominal)
        tau_max = design.rig.tau_max if self.exogenous else None
        self.limit = None if tau_max is None else float(tau_max)
        self._plant = {k: params[k] for k in _PLANT_KEYS}
        self._constants()
        self._buffers(nb)

    def _constants(self) -> None:
        m, R, J, J_B, g = (self._plant[k] for k in _PLANT_KEYS)
        # as arrays (0-d for one plant): a ufunc takes them faster than Python floats
        self.c_centripetal = np.asarray(m / (m + J_B / (R * R)))  # m / (m + J_B/R^2)
        self.m, self.g, self.two_g = np.asarray(m), np.asarray(g), np.asarray(2.0 * g)
        self.j_total = np.asarray(J + J_B)

    def _buffers(self, nb: int) -> None:
        self.nb = nb
        self._work = np.empty((_WORK_ROWS, nb))

    def _work_for(self, width: int) -> np.ndarray:
        """The scratch rows for ``width`` members (a batch of plants needs width nb)."""
        work = self._work
        if work.shape[1] < width:
            self._work = work = np.empty((_WORK_ROWS, width))
        return work if work.shape[1] == width else work[:, :width]

    def select(self, keep: np.ndarray) -> None:
        """Keep only the members ``keep`` (a boolean mask or indices of the current batch)."""
        self._plant = {
            k: (v[keep] if isinstance(v, np.ndarray) else v) for k, v in self._plant.items()
        }
        self._constants()
        self._buffers(int(np.count_nonzero(keep)) if keep.dtype == bool else keep.size)

    def __call__(self, t: float, Y: np.ndarray, u: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Write dx/dt at time t [s] of the states Y with inputs u (r_noise, tau_dist rows;
        none for an ideal loop).

        Every operation on two rows writes into one of them where it can: an in-place
        ufunc costs about half of one that writes a third array.
        """
        r_ref, r_ref_dot, theta_ref, theta_ref_dot, tau_ref = self.nominal_table(t).tolist()
        k = self.gains(t).tolist()
        work = self._work_for(Y.shape[1])
        tau, w, a, b, r_error = work[0], work[1], work[2], work[3], work[4]
        # control law: tau = tau* - k^T (x - x*) [- k_I z], as tau*' - sum k_i x_i, with
        # x - x* the observer's x_hat_delta, or the plant's state with r_m = r + n for r
        # (the k_i x*_i and k_1 n go into the offset tau*' and the sum)
        if self.output_feedback:
            rows, tau_offset = Y[4:8], tau_ref
        else:
            rows = Y[0:4]
            tau_offset = tau_ref + (k[0] * r_ref + k[1] * r_ref_dot + k[2] * theta_ref
                                    + k[3] * theta_ref_dot)  # fmt: skip
        np.multiply(rows[0], k[0], out=tau)
        for row, gain in zip(rows[1:4], k[1:4], strict=True):
            np.multiply(row, gain, out=w)
            np.add(tau, w, out=tau)
        if self.exogenous and not self.output_feedback:
            np.multiply(u[0], k[0], out=w)
            np.add(tau, w, out=tau)
        if self.output_feedback or self.with_integral:
            # sensor: r_m - r* (the measured tracking error; r_m = r + n on the rig)
            np.subtract(Y[0], r_ref, out=r_error)
            if self.exogenous:
                np.add(r_error, u[0], out=r_error)
        if self.with_integral:
            np.multiply(Y[-1], k[4], out=w)
            np.add(tau, w, out=tau)
            out[-1] = r_error  # z' = r_m - r*
        np.subtract(tau_offset, tau, out=tau)
        if self.limit is not None:
            np.clip(tau, -self.limit, self.limit, out=tau)  # tau_sat
        if self.output_feedback:
            self._observer(t, Y[4:8], r_error, tau, tau_ref, out[4:8], a, w)
        if self.exogenous:
            np.add(tau, u[1], out=tau)  # tau_applied
        self._plant_rates(Y, tau, out, w, a, b)
        return out

    def _plant_rates(self, Y, tau_applied, out, w, a, b) -> None:
        """Eq. (2) into ``out[:4]`` (``tau_applied`` is overwritten; ``w, a, b`` scratch rows):

        r'' = c_c (r theta_dot^2 - g sin theta),
        theta'' = (tau_applied - m r (2 r_dot theta_dot + g cos theta)) / (m r r + J + J_B),

        c_c = m / (m + J_B/R^2), with g sin and g cos from one tangent.
        """
        r, r_dot, theta, theta_dot = Y[0], Y[1], Y[2], Y[3]
        g_sin, g_cos = self._gravity_terms(theta, w, a)
        np.square(theta_dot, out=b)  # r'' = c_c (r theta_dot^2 - g sin)
        np.multiply(b, r, out=b)
        np.subtract(b, g_sin, out=b)
        np.multiply(b, self.c_centripetal, out=out[1])
        np.multiply(r_dot, _TWO, out=b)  # theta'': m r (2 r_dot theta_dot + g cos)
        np.multiply(b, theta_dot, out=b)
        np.add(b, g_cos, out=b)
        np.multiply(b, r, out=b)
        np.multiply(b, self.m, out=b)
        np.subtract(tau_applied, b, out=tau_applied)
        np.multiply(r, self.m, out=b)  # m r r + J + J_B
        np.multiply(b, r, out=b)
        np.add(b, self.j_total, out=b)
        np.divide(tau_applied, b, out=out[3])
        out[0:4:2] = Y[1:4:2]  # r' = r_dot, theta' = theta_dot

    def _gravity_terms(self, theta, s, c) -> tuple[np.ndarray, np.ndarray]:
        """g sin(theta) into ``s`` and g cos(theta) into ``c``, from t = tan(theta/2) and
        p = 2 g / (1 + t^2): g sin = t p, g cos = p - g.  Returns (s, c).

        One vectorized tangent instead of numpy's scalar-loop sine and cosine (about 6x
        cheaper here); within a few ulp of g of g np.sin and g np.cos for |theta| < pi.
        """
        np.multiply(theta, _HALF, out=s)
        np.tan(s, out=s)  # t
        np.square(s, out=c)
        np.add(c, _ONE, out=c)
        np.divide(self.two_g, c, out=c)  # p
        np.multiply(s, c, out=s)
        np.subtract(c, self.g, out=c)
        return s, c

    def _observer(self, t, xd, r_error, tau_sat, tau_ref, out, innovation, w) -> None:
        """x_hat_delta' = A x_hat_delta + b (tau_sat - tau*) + H (r_m - r* - x_hat_delta_1)."""
        a21, a23, a24, a41, a42, a43, a44, b4 = self.entries(t).tolist()
        h1, h2, h3, h4 = self.observer_gains(t).tolist()
        np.subtract(r_error, xd[0], out=innovation)
        np.multiply(innovation, h1, out=out[0])
        out[0] += xd[1]
        np.multiply(innovation, h3, out=out[2])
        out[2] += xd[3]
        np.multiply(xd[0], a21, out=out[1])
        for row, a in ((xd[2], a23), (xd[3], a24), (innovation, h2)):
            np.multiply(row, a, out=w)
            out[1] += w
        np.subtract(tau_sat, tau_ref, out=out[3])
        out[3] *= b4
        for row, a in ((xd[0], a41), (xd[1], a42), (xd[2], a43), (xd[3], a44), (innovation, h4)):
            np.multiply(row, a, out=w)
            out[3] += w

    def agrees(self, plan, params: dict, t0: float, Y: np.ndarray, *, rtol: float = 1e-12,
               seed: int = 0) -> bool:
        """Whether this right-hand side is the plan's (the loop's blocks) near the states Y.

        Compared at three times from t0 on and at Y perturbed at random (and random
        inputs), member by member, relative to each derivative's scale.
        """
        rng = np.random.default_rng(seed)
        for t in (t0, t0 + 2.5, t0 + 4.75):
            X = Y + rng.normal(0.0, 0.02, Y.shape)
            u = rng.normal(0.0, 1e-3, (plan.ninputs, Y.shape[1]))
            expected = plan.rhs(t, X, u, params)
            got = self(t, X, u, np.empty_like(X))
            scale = 1.0 + np.abs(expected).max(axis=1, keepdims=True)
            if not np.all(np.abs(got - expected) <= rtol * scale):
                return False
        return True


def batch_rhs(plan, params: dict, t0: float, states: np.ndarray):
    """The in-place right-hand side ``f(t, Y, out)`` of an ideal loop, any batch width; or None.

    For a plan whose loop's ``design`` has no rig (the loops of :mod:`bbtool.loops.diagram`),
    has no inputs and one plant for all members (scalar ``m, R, J, J_B, g``): a
    :class:`RigRHS`, used only where it agrees with the plan near ``states`` (n, P) at
    time ``t0`` [s] (:meth:`RigRHS.agrees`).  Pass states that do not depend on the batch
    (e.g. the grid's pilots), so that neither does the choice.  None means: evaluate the
    plan.
    """
    design = getattr(plan.loop, "design", None)
    if design is None or design.rig is not None or plan.ninputs or not states.shape[1]:
        return None
    try:
        if any(np.ndim(params[k]) for k in _PLANT_KEYS):
            return None
        kernel = RigRHS(design, params, states.shape[1])
        if kernel.nstates != plan.nstates or not kernel.agrees(plan, params, t0, states):
            return None
    except (KeyError, AttributeError, TypeError, ValueError):
        return None
    u = np.zeros((0, 1))

    def rhs(t, Y, out):
        kernel(t, Y, u, out)

    rhs.kernel = kernel
    return rhs
