"""Quasi-sliding-mode control of the wheelchair with the pendulum (Section 4.2)."""

from __future__ import annotations

from typing import Any, ClassVar

import jax.numpy as jnp
from jax import Array

from jaxchair._pytree import check_fields, pytree_dataclass
from jaxchair._xla.barriers import fusion_barrier
from jaxchair._xla.linalg import symmetric_inverse_3x3
from jaxchair._xla.products import add
from jaxchair.control._base import Controller, register_controller, tracking_errors
from jaxchair.physics import ChairState, PhysicalParams, Reference, desired_at
from jaxchair.physics.pendulum import pendulum_coefficients, pendulum_trig


@pytree_dataclass
class QSMCGains:
    """QSMC gains; defaults are the paper's (Section 5.1).

    Arguments:
    - `c1`, `c2`: slopes of the sliding surfaces (Eq. 5).
    - `rho1`, `rho2`: reaching gains of Eq. 22.
    - `eps1`, `eps2`: boundary widths of Eq. 22's sigmoid σ / (|σ| + ε).
    """

    c1: Any = 1.0
    c2: Any = 0.4
    rho1: Any = 0.2
    rho2: Any = 0.2
    eps1: Any = 0.05
    eps2: Any = 0.05

    RULES: ClassVar[dict[str, str]] = {
        "c1": "positive",
        "c2": "positive",
        "rho1": "nonnegative",
        "rho2": "nonnegative",
        "eps1": "positive",
        "eps2": "positive",
    }
    """Each gain's validation rule (`jaxchair._pytree.RULE_TESTS`): refused here when
    concrete, flagged in the run's `invalid_input` by `input_validity` when traced."""

    def __post_init__(self) -> None:
        check_fields(self, self.RULES)


@register_controller("qsmc", model="pendulum")
def qsmc() -> Controller:
    """QSMC, Eqs. (5), (22), (23).

    Eq. (23) is the solution of `[[M⁻¹12, M⁻¹13], [M⁻¹22, M⁻¹23]] [τ_w, τ_p]ᵀ = [F1, F2]ᵀ`;
    it is computed as that 2×2 solve (no division by M⁻¹23, which can vanish). Its
    determinant is reported as the diagnostic `decoupling_det`; where it is exactly zero the
    torques are set to zero rather than inf, and the run's `min_abs_det` metric shows it.
    """

    def control(
        state: ChairState,
        t: Array,
        reference: Reference,
        nominal: PhysicalParams,
        gains: QSMCGains,
    ) -> tuple[Array, dict]:
        desired = desired_at(reference, t)
        e1, e2, e3, e4 = tracking_errors(state, desired)

        def trig_and_inverse(q: Array) -> tuple:
            trig = pendulum_trig(q)
            m = pendulum_coefficients(q, jnp.zeros_like(q), nominal, trig)  # M needs no q̇
            # M⁻¹_ij is an element of M̂⁻¹ (SPEC); M̂ is symmetric, so M⁻¹21 = M⁻¹12.
            return trig, symmetric_inverse_3x3(m.m11, m.m12, m.m13, m.m22, m.m23, m.m33)

        # t comes from the loop's step counter: an unbatched barrier. M̂⁻¹ depends on q
        # alone, so it is computed behind the barrier with the trig: the law's own fused
        # loop is then small enough that XLA:CPU does not split it (BENCHMARKS.md).
        trig, inverse = fusion_barrier(jnp.asarray(t) >= 0, trig_and_inverse, state.q)
        inv11, inv12, inv13, inv22, inv23, _ = inverse
        c = pendulum_coefficients(state.q, state.dq, nominal, trig)
        hg1, hg2, hg3 = c.h1 + c.g1, add(c.h2, c.g2), c.h3 + c.g3  # G2 = 0 unless a slope
        sigma1 = gains.c1 * e1 + e2  # Eq. 5
        sigma2 = gains.c2 * e3 + e4
        f1 = (
            -gains.rho1 * sigma1 / (jnp.abs(sigma1) + gains.eps1)  # Eq. 22
            - gains.c1 * e2
            + inv11 * hg1
            + inv12 * hg2
            + inv13 * hg3
            + desired.ddtheta_b
        )
        f2 = (
            -gains.rho2 * sigma2 / (jnp.abs(sigma2) + gains.eps2)
            - gains.c2 * e4
            + inv12 * hg1
            + inv22 * hg2
            + inv23 * hg3
            + desired.ddtheta_w
        )
        # Eq. 23 as the 2×2 solve [[M⁻¹12, M⁻¹13], [M⁻¹22, M⁻¹23]] [τ_w, τ_p]ᵀ = [F1, F2]ᵀ.
        a11, a12, a21, a22 = inv12, inv13, inv22, inv23
        det = a11 * a22 - a12 * a21
        singular = det == 0
        safe_det = jnp.where(singular, 1.0, det)
        tau_w = jnp.where(singular, 0.0, (a22 * f1 - a12 * f2) / safe_det)
        tau_p = jnp.where(singular, 0.0, (a11 * f2 - a21 * f1) / safe_det)
        return jnp.stack([tau_w, tau_p]), {
            "sigma1": sigma1,
            "sigma2": sigma2,
            "decoupling_det": det,
        }

    return Controller(
        name="qsmc",
        model="pendulum",
        gains_type=QSMCGains,
        control=control,
        diagnostic_names=("sigma1", "sigma2", "decoupling_det"),
    )
