"""The reference every bench implementation is held to: `jaxchair.simulate`, vmapped."""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

import jaxchair as jc


def library_metrics(
    controller: str,
    inputs: Sequence[np.ndarray],
    config: jc.SimConfig,
    dtype=jnp.float64,
) -> dict[str, np.ndarray]:
    """SPEC's metrics of `simulate(record=False)` for each scenario of `inputs`
    (θ_b0, Δm_b, ω_d arrays) on the controller's model, name -> array."""
    model = jc.get_model(jc.control.DEFAULT_MODEL[controller])
    ctrl = jc.get_controller(controller)

    def one(theta_b0, delta_m_b, omega_d):
        s = jc.make_scenario(
            model, theta_b0=theta_b0, omega_d=omega_d, delta_m_b=delta_m_b, dtype=dtype
        )
        return jc.simulate(model, ctrl, s, config=config, record=False).metrics

    m = jax.jit(jax.vmap(one))(*(jnp.asarray(v, dtype) for v in inputs))
    return {name: np.asarray(getattr(m, name)) for name in jc.sim.METRIC_NAMES}
