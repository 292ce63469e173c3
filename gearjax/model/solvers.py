"""The Runge-Kutta steppers `simulate` drives through diffrax (docs/model/numerics.md).

Kept apart from `simulate` so that diffrax is imported only when a program is traced.
"""

from __future__ import annotations

from typing import ClassVar

import diffrax
import jax.numpy as jnp
import numpy as np


class RK4(diffrax.AbstractERK):
    """Classical 4th-order Runge-Kutta. It has no embedded error estimate (`b_error` is
    zero), so it is for fixed steps (`ConstantStepSize`) only; dense output by cubic
    Hermite interpolation.

    Through diffrax's tableau machinery, which runs the four stages in an inner loop;
    `simulate` uses `RK4Unrolled`, the same method with the stages written out, which is
    faster. This class is the reference it is tested against."""

    tableau: ClassVar[diffrax.ButcherTableau] = diffrax.ButcherTableau(
        c=np.array([0.5, 0.5, 1.0]),
        b_sol=np.array([1 / 6, 1 / 3, 1 / 3, 1 / 6]),
        b_error=np.zeros(4),
        a_lower=(np.array([0.5]), np.array([0.0, 0.5]), np.array([0.0, 0.0, 1.0])),
    )
    interpolation_cls: ClassVar = diffrax.ThirdOrderHermitePolynomialInterpolation.from_k

    def order(self, terms):
        return 4


class RK4Unrolled(diffrax.AbstractSolver):
    """`RK4` with its four stages written out instead of diffrax's tableau loop: the same
    steps and the same cubic Hermite dense output, up to the order of the rounding
    (tests/test_dynamics.py: translations within 2.3e-15 and rates within 1.1e-12 of their
    largest values after 0.05 s). `simulate(solver="rk4")` uses it unless `adjoint="reverse"`:
    it is faster per step forward and in forward mode, while under `jax.grad` its reverse
    pass is the slower one (benchmarks/README.md has the measurements). Where `args` has a
    `for_step(t0, y0)` (`dynamics.Model`), the stages of a step are evaluated with what it
    returns: with manufacturing errors, each pair's teeth and the runout's sines and
    cosines found once per step instead of at every stage (`dynamics.StepConstants`)."""

    term_structure: ClassVar = diffrax.AbstractTerm
    interpolation_cls: ClassVar = diffrax.ThirdOrderHermitePolynomialInterpolation.from_k

    def order(self, terms):
        return 4

    def init(self, terms, t0, t1, y0, args):
        return None

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        h = t1 - t0
        # what the model holds for the stages of one step (`dynamics.Model.for_step`)
        args = args.for_step(t0, y0) if hasattr(args, "for_step") else args
        k1 = terms.vf(t0, y0, args)
        k2 = terms.vf(t0 + 0.5 * h, y0 + (0.5 * h) * k1, args)
        k3 = terms.vf(t0 + 0.5 * h, y0 + (0.5 * h) * k2, args)
        k4 = terms.vf(t1, y0 + h * k3, args)
        y1 = y0 + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        # first and last stage increments, as diffrax's tableau RK4 hands them to from_k
        dense_info = dict(y0=y0, y1=y1, k=jnp.stack([h * k1, h * k4]))
        return y1, None, dense_info, None, diffrax.RESULTS.successful

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)


SOLVERS = {"rk4": RK4, "tsit5": diffrax.Tsit5, "dopri5": diffrax.Dopri5, "dopri8": diffrax.Dopri8,
           "kvaerno5": diffrax.Kvaerno5}


__all__ = ["RK4", "RK4Unrolled", "SOLVERS"]
