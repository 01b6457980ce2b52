"""Hierarchical sliding-mode control of the conventional wheelchair (Section 4.1)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar

import jax.numpy as jnp
from jax import Array

from jaxchair._pytree import check_fields, pytree_dataclass
from jaxchair._xla.barriers import fusion_barrier
from jaxchair._xla.linalg import symmetric_inverse_2x2
from jaxchair._xla.products import add
from jaxchair.control._base import Controller, register_controller, tracking_errors
from jaxchair.physics import ChairState, PhysicalParams, Reference, desired_at
from jaxchair.physics.conventional import conventional_coefficients, conventional_trig


@pytree_dataclass
class HSMCGains:
    """HSMC gains; defaults are the paper's (Section 5.1).

    Arguments:
    - `c1`, `c2`: slopes of the first-layer surfaces σ1 = c1 e1 + e2, σ2 = c2 e3 + e4 (Eq. 5).
    - `alpha`, `beta`: weights of the second-layer surface σ_s = α σ1 + β σ2 (Eq. 12).
    - `k1`, `k2`: switching and proportional reaching gains (Eq. 16).
    """

    c1: Any = 1.5
    c2: Any = 0.05
    alpha: Any = 1.0
    beta: Any = 0.03
    k1: Any = 1.0
    k2: Any = 0.36

    RULES: ClassVar[dict[str, str]] = {
        "c1": "positive",
        "c2": "positive",
        "alpha": "finite",
        "beta": "finite",
        "k1": "nonnegative",
        "k2": "nonnegative",
    }
    """Each gain's validation rule (`jaxchair._pytree.RULE_TESTS`): refused here when
    concrete, flagged in the run's `invalid_input` by `input_validity` when traced."""

    def __post_init__(self) -> None:
        check_fields(self, self.RULES)


@register_controller("hsmc", model="conventional")
def hsmc(switching: Callable[[Array], Array] = jnp.sign) -> Controller:
    """HSMC, Eqs. (5), (10), (11), (12), (17), exactly as printed.

    Arguments:
    - `switching`: the reaching law's sign function; `jnp.sign` (sign(0) = 0) reproduces
      the paper. `smooth_sign(width)` is the differentiable option for gradients.
    """

    def control(
        state: ChairState,
        t: Array,
        reference: Reference,
        nominal: PhysicalParams,
        gains: HSMCGains,
    ) -> tuple[Array, dict]:
        desired = desired_at(reference, t)
        e1, e2, e3, e4 = tracking_errors(state, desired)
        # t comes from the loop's step counter: an unbatched barrier for the trig.
        trig = fusion_barrier(jnp.asarray(t) >= 0, conventional_trig, state.q)
        c = conventional_coefficients(state.q, state.dq, nominal, trig)
        # M⁻¹_ij is an element of M̂⁻¹ (SPEC); H1 + G1 = G1 and H2 + G2 = H2 (Section 3.1),
        # unless the controller believes in a slope (G2 ≠ 0).
        inv11, inv12, inv22 = symmetric_inverse_2x2(c.m11, c.m12, c.m22)
        hg1, hg2 = c.g1, add(c.h2, c.g2)
        sigma1 = gains.c1 * e1 + e2  # Eq. 5
        sigma2 = gains.c2 * e3 + e4
        # Eq. 10: equivalent controls of each first-layer surface.
        tau_w1 = (-gains.c1 * e2 + inv11 * hg1 + inv12 * hg2 + desired.ddtheta_b) / inv12
        tau_w2 = (-gains.c2 * e4 + inv12 * hg1 + inv22 * hg2 + desired.ddtheta_w) / inv22
        sigma_s = gains.alpha * sigma1 + gains.beta * sigma2  # Eq. 12
        # Eq. 17, with its cross terms (α M⁻¹12 τ_w2, β M⁻¹22 τ_w1) as printed.
        tau_ws = (
            -gains.k1 * switching(sigma_s)
            - gains.k2 * sigma_s
            - gains.alpha * inv12 * tau_w2
            - gains.beta * inv22 * tau_w1
        ) / (gains.alpha * inv12 + gains.beta * inv22)
        tau_w = tau_w1 + tau_w2 + tau_ws  # Eq. 11
        return jnp.stack([tau_w]), {"sigma1": sigma1, "sigma2": sigma2, "sigma_s": sigma_s}

    return Controller(
        name="hsmc",
        model="conventional",
        gains_type=HSMCGains,
        control=control,
        diagnostic_names=("sigma1", "sigma2", "sigma_s"),
        options={"switching": getattr(switching, "__name__", repr(switching))},
    )
