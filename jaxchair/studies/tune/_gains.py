"""Log-space gains and the batch gradient step.

Gains are optimised in log space (`log_gains` / `gains_from_log`): they stay positive and
a step changes each by a relative amount whatever its scale. `batch_value_and_grad` gives a
batch's aggregated value and gradient from per-scenario ones (vmapped), so a scenario
whose cost or gradient is not finite is dropped and counted rather than turning the
batch's into NaN; `default_optimizer` is the step (optax: clipped Adam, cosine schedule).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from jaxchair.control import Controller
from jaxchair.io import gains_to_dict
from jaxchair.sim import Scenario


def log_gains(controller: Controller, gains: Any, names: tuple[str, ...]) -> Array:
    """The optimiser's variables: log of the gains named in `names` (all must be > 0)."""
    values = gains_to_dict(gains)
    bad = [n for n in names if not values[n] > 0]
    if bad:
        raise ValueError(
            f"cannot tune gain(s) {bad} of {controller.name!r} from a value <= 0 (gains are "
            f"tuned in log space); start from positive values or leave them out of --tune"
        )
    return jnp.log(jnp.asarray([values[n] for n in names]))


def gains_from_log(
    controller: Controller, base: Any, names: tuple[str, ...], log_values: Array
) -> Any:
    """`base` with the gains in `names` replaced by `exp(log_values)` (traceable)."""
    values = {n: getattr(base, n) for n in controller.gain_names}
    values.update({n: jnp.exp(log_values[i]) for i, n in enumerate(names)})
    # Unflatten, not the constructor: under jit the values are tracers, and validation
    # already ran on `base`.
    treedef = jax.tree_util.tree_structure(base)
    return jax.tree_util.tree_unflatten(treedef, [values[f.name] for f in dataclasses.fields(base)])


class BatchValue(NamedTuple):
    """One batch's aggregated objective and what went into it."""

    value: Array  # the risk measure of the finite per-scenario costs
    grad: Array  # d value / d log-gains (zeros where nothing was finite)
    costs: Array  # per-scenario costs (NaN where not finite)
    n_dropped: Array  # scenarios whose cost or gradient was not finite


def batch_value_and_grad(
    cost_fn: Callable[[Array, Scenario], Array],
    risk: Callable[[Array], Array],
    scenario_clip: float | None = None,
) -> Callable[[Array, Scenario], BatchValue]:
    """Aggregate per-scenario costs and gradients, dropping any that are not finite.

    Arguments:
    - `cost_fn(log_gains, scenario) -> cost`: one scenario's cost.
    - `risk`: per-scenario costs -> one number (`mean_risk()`, `cvar_risk()`, ...).
    - `scenario_clip`: if set, each scenario's gradient is scaled down to at most this
      many times the batch's median gradient norm before aggregation. Gradients through
      a long rollout of a chaotic run (a spinning pendulum) can be orders of magnitude
      larger than the rest and point anywhere; this keeps one of them from steering the
      step. `None`: the exact gradient of `risk`.

    The gradient of `risk` is assembled as Σ_i ∂risk/∂J_i ∇J_i from per-scenario
    gradients (vmapped), so one scenario's NaN never reaches the others' sum.
    """
    per_scenario = jax.vmap(jax.value_and_grad(cost_fn), in_axes=(None, 0))

    def run(log_values: Array, scenarios: Scenario) -> BatchValue:
        costs, grads = per_scenario(log_values, scenarios)
        return aggregate(costs, grads, risk, scenario_clip)[0]

    return run


def aggregate(
    costs: Array, grads: Array, risk: Callable[[Array], Array], scenario_clip: float | None
) -> tuple[BatchValue, Array]:
    """A batch's `BatchValue` from per-scenario costs `(n,)` and gradients `(n, d)` (any
    estimate of them), and the per-scenario gradients as they entered the sum (zeroed where
    dropped, clipped): `batch_value_and_grad`'s aggregation, shared by every estimator."""
    finite = jnp.isfinite(costs) & jnp.all(jnp.isfinite(grads), axis=-1)
    n_finite = jnp.sum(finite)
    # Dropped scenarios get the worst finite cost (so a CVaR still sees a bad batch) and
    # no gradient.
    worst = jnp.max(jnp.where(finite, costs, -jnp.inf))
    filled = jnp.where(finite, costs, jnp.where(n_finite > 0, worst, 0.0))
    value, weights = jax.value_and_grad(risk)(filled)
    weights = jnp.where(finite, weights, 0.0)
    grads = jnp.where(finite[:, None], grads, 0.0)
    if scenario_clip is not None:
        norms = jnp.linalg.norm(grads, axis=-1)
        median = jnp.nanmedian(jnp.where(finite, norms, jnp.nan))
        limit = jnp.where(n_finite > 0, scenario_clip * median, jnp.inf)  # none: no clip
        grads = grads * jnp.minimum(1.0, limit / jnp.maximum(norms, 1e-300))[:, None]
    grad = jnp.sum(weights[:, None] * grads, axis=0)
    out = BatchValue(
        value=value,
        grad=grad,
        costs=jnp.where(finite, costs, jnp.nan),
        n_dropped=costs.shape[0] - n_finite,
    )
    return out, grads


def default_optimizer(learning_rate: float = 0.05, steps: int = 60, clip_norm: float = 1.0) -> Any:
    """Adam on log-gains after global-norm clipping, its rate cosine-decayed to 10 %."""
    import optax  # loaded when a search runs, not by `import jaxchair`

    schedule = optax.cosine_decay_schedule(learning_rate, max(steps, 1), alpha=0.1)
    return optax.chain(optax.clip_by_global_norm(clip_norm), optax.adam(schedule))
