"""Gradient estimators: how `tune` turns a batch of scenarios into a step direction.

Each is a frozen dataclass with one method, `estimate(problem, risk, x, scenarios, key)
-> Estimate` (traceable, jit it), and `scenario_steps(batch, n_steps)`, the closed-loop
steps one call simulates, so searches compare at equal simulated work. They share only the
aggregation (`aggregate`: non-finite scenarios dropped, per-scenario clipping, the risk's
weights), and know nothing of each other.

- `FirstOrder()`: the exact gradient through the checkpointed rollout (`tune`'s default).
- `ShortHorizon(window_s, windows)`: gradients of the cost over short windows started from
  states along a stop-gradient rollout (truncated backpropagation through time).
- `ZerothOrder(sigma, samples, antithetic)`: the Gaussian-smoothing estimate of the
  gradient of J_σ(x) = E_ε J(x + σε), from costs alone (no backpropagation).
- `Blend(sigma, samples, outlier)`: per scenario, the first- and zeroth-order estimates of
  ∇J_σ weighted by their inverse measured variances (Suh et al., ICML 2022, α-order), the
  zeroth-order one alone where the first-order one is not finite or its norm an outlier.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import replace
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from jaxchair._validate import integer, number
from jaxchair.control import Controller
from jaxchair.physics import Model
from jaxchair.sim import Scenario, SimConfig, closed_loop
from jaxchair.studies.tune._gains import aggregate
from jaxchair.studies.tune._objective import TuneObjective, scenario_cost


class Estimate(NamedTuple):
    """One batch's value and gradient estimate, and what a variance measurement needs.

    - `value`: the risk of the per-scenario costs at `x`; `grad`: its gradient estimate.
    - `costs`: per-scenario costs at `x` (NaN where dropped); `n_dropped`: their count.
    - `per_scenario`: `(n, d)` each scenario's gradient estimate as it entered the sum.
    - `weight`: `(n,)` `Blend`'s weight of the first-order estimate (1 first-order only, 0
      zeroth-order only).
    """

    value: Array
    grad: Array
    costs: Array
    n_dropped: Array
    per_scenario: Array
    weight: Array


class CostProblem(NamedTuple):
    """What an estimator differentiates: `cost(x, scenario)`, one run's cost (NaN where the
    inputs are not a chair), and the pieces a windowed estimator rebuilds it from.

    - `model`, `controller`, `objective`, `config`: the training run (`config.n_steps`).
    - `gains_of(x)`: the gains of the search variables `x` (a parameterization's).
    - `checkpoint_every`, `scenario_clip`: as in `TuneSettings`.
    """

    cost: Callable[[Array, Scenario], Array]
    model: Model
    controller: Controller
    objective: TuneObjective
    config: SimConfig
    gains_of: Callable[[Array], Any]
    checkpoint_every: int | None = None
    scenario_clip: float | None = 3.0


def _estimate(batch: Any, grads: Array, weight: Array, risk: Callable, clip: Any) -> Estimate:
    out, entered = aggregate(batch, grads, risk, clip)
    return Estimate(out.value, out.grad, out.costs, out.n_dropped, entered, weight)


@dataclasses.dataclass(frozen=True)
class FirstOrder:
    """The exact gradient of each scenario's cost through the checkpointed rollout, clipped
    per scenario at `scenario_clip` times the batch median (`batch_value_and_grad`)."""

    def scenario_steps(self, batch: int, config: SimConfig) -> int:
        """One rollout per scenario (its reverse pass recomputes, not counted)."""
        return batch * config.n_steps

    def estimate(self, problem: CostProblem, risk, x, scenarios, key) -> Estimate:
        """`Estimate` of the batch (`key` unused)."""
        costs, grads = jax.vmap(jax.value_and_grad(problem.cost), in_axes=(None, 0))(x, scenarios)
        return _estimate(costs, grads, jnp.ones_like(costs), risk, problem.scenario_clip)


@dataclasses.dataclass(frozen=True)
class ShortHorizon:
    """Gradients over short windows: the rollout at `x` runs with its gradient stopped, and
    from its state at `windows` evenly spaced instants (the first at t = 0, the last ending
    at the horizon) the cost of `window_s` seconds is differentiated; a scenario's estimate
    is the mean over its windows (Eq.-free truncated backpropagation: the Jacobians of long
    chaotic rollouts are what it cuts off, with their bias).

    A window starts from the recorded plant state with the wheel angle shifted by −ω_d t0
    (the dynamics do not depend on θ_w, so the reference θ_wd = ω_d t is met as at t0) and
    each push shifted by −t0. It starts its sensor and actuator paths afresh (no delay
    history, no motor lag state, the noise sequence from its start) and, for a controller
    with state (`Controller.init_state`), from a fresh controller state: approximations the
    windows' bias includes.

    Arguments:
    - `window_s`: each window's length (s), at most the training horizon.
    - `windows`: windows per scenario (≥ 1).
    """

    window_s: float = 0.5
    windows: int = 4

    def __post_init__(self) -> None:
        window_s = number("ShortHorizon.window_s", self.window_s, positive=True)
        object.__setattr__(self, "window_s", window_s)
        object.__setattr__(self, "windows", integer("ShortHorizon.windows", self.windows, low=1))

    def _layout(self, config: SimConfig) -> tuple[int, int]:
        w = round(self.window_s / config.dt)
        if not 1 <= w <= config.n_steps:
            raise ValueError(
                f"ShortHorizon.window_s: {self.window_s!r} s must be at least one step and at "
                f"most the training horizon ({config.T} s)"
            )
        return w, (config.n_steps - w) // max(self.windows - 1, 1)

    def scenario_steps(self, batch: int, config: SimConfig) -> int:
        """The stop-gradient rollout and the cost at `x` (a horizon each), and each window."""
        return batch * (2 * config.n_steps + self.windows * self._layout(config)[0])

    def estimate(self, problem: CostProblem, risk, x, scenarios, key) -> Estimate:
        """`Estimate` of the batch (`key` unused): the value is the full cost's."""
        w, stride = self._layout(problem.config)
        window = dataclasses.replace(problem.config, T=w * problem.config.dt)
        sim = closed_loop(problem.model, problem.controller, problem.config)

        def one(sc: Scenario) -> tuple[Array, Array]:
            gains = jax.lax.stop_gradient(problem.gains_of(x))
            run = lambda c, _: (sim.step(c, sc, gains)[0], None)  # noqa: E731
            hop = lambda c, _: (jax.lax.scan(run, c, None, length=stride)[0], c.state)  # noqa: E731
            _, states = jax.lax.scan(hop, sim.init(sc, gains), None, length=self.windows)
            t0 = jnp.arange(self.windows, dtype=x.dtype) * stride * problem.config.dt

            def window_cost(y: Array, state: Any, t: Array) -> Array:
                return scenario_cost(
                    problem.model, problem.controller, window_scenario(sc, state, t),
                    problem.gains_of(y), problem.objective, window, None, check_inputs=False,
                )[0]  # fmt: skip

            grads = jax.vmap(jax.grad(window_cost), in_axes=(None, 0, 0))(x, states, t0)
            return jax.lax.stop_gradient(problem.cost(x, sc)), jnp.mean(grads, axis=0)

        costs, grads = jax.vmap(one)(scenarios)
        return _estimate(costs, grads, jnp.ones_like(costs), risk, problem.scenario_clip)


def window_scenario(scenario: Scenario, state: Any, t0: Array) -> Scenario:
    """`scenario` as seen from time `t0` in state `state` (`ShortHorizon`'s windows): the
    wheel angle shifted by −ω_d t0 (the reference θ_wd = θ_w0 + ω_d t then reads the same
    error at the window's t = 0; the dynamics do not depend on θ_w) and each push by −t0.

    Arguments:
    - `scenario`: the run's; `state`: its plant state at `t0`; `t0`: the window's start (s).
    """
    q = state.q.at[1].add(-scenario.reference.omega_d * t0)
    push = scenario.push
    push = None if push is None else replace(push, start=jnp.asarray(push.start) - t0)
    return replace(scenario, initial=replace(state, q=q), push=push)


def _directions(key: Array, x: Array, scenarios: Scenario, samples: int) -> Array:
    """`samples` directions ε ~ N(0, I) per scenario, `(n, samples, d)`: independent
    across scenarios, so their estimates are too."""
    n = jax.tree_util.tree_leaves(scenarios)[0].shape[0]
    return jax.random.normal(key, (n, samples, x.shape[0]), x.dtype)


def _costs_at(problem: CostProblem, points: Array, scenarios: Scenario) -> Array:
    """Scenario i's cost at each of its points `(n, s, d)`: `(n, s)`, one vmapped batch."""
    return jax.vmap(jax.vmap(problem.cost, in_axes=(0, None)))(points, scenarios)


@dataclasses.dataclass(frozen=True)
class ZerothOrder:
    """∇J_σ(x) ≈ mean_s[(J(x + σε_s) − J(x − σε_s)) ε_s] / (2σ), ε_s ~ N(0, I), batched
    through `vmap` (no backpropagation); one-sided, `(J(x + σε) − J(x)) ε / σ`, where
    `antithetic` is False. Pairs with a non-finite cost are left out of a scenario's mean.

    Arguments:
    - `sigma`: the smoothing scale, in the search variables' units (log-gains: relative).
    - `samples`: directions per scenario and call.
    - `antithetic`: evaluate ±σε (True) or +σε against the cost at x.
    """

    sigma: float = 0.05
    samples: int = 4
    antithetic: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "sigma", number("ZerothOrder.sigma", self.sigma, positive=True))
        object.__setattr__(self, "samples", integer("ZerothOrder.samples", self.samples, low=1))

    def scenario_steps(self, batch: int, config: SimConfig) -> int:
        """The cost at x and at each perturbed point (2 per sample antithetic, else 1)."""
        return batch * config.n_steps * (1 + self.samples * (2 if self.antithetic else 1))

    def estimate(self, problem: CostProblem, risk, x, scenarios, key) -> Estimate:
        """`Estimate` of the batch from costs alone, directions drawn from `key`."""
        costs = jax.vmap(problem.cost, in_axes=(None, 0))(x, scenarios)
        eps = _directions(key, x, scenarios, self.samples)
        up = _costs_at(problem, x + self.sigma * eps, scenarios)
        if self.antithetic:
            diff = (up - _costs_at(problem, x - self.sigma * eps, scenarios)) / (2 * self.sigma)
        else:
            diff = (up - costs[:, None]) / self.sigma
        ok = jnp.isfinite(diff)
        count = jnp.sum(ok, axis=1)
        grads = jnp.sum(jnp.where(ok, diff, 0.0)[..., None] * eps, axis=1)
        grads = jnp.where(count[:, None] > 0, grads / jnp.maximum(count, 1)[:, None], jnp.nan)
        return _estimate(costs, grads, jnp.zeros_like(costs), risk, problem.scenario_clip)


@dataclasses.dataclass(frozen=True)
class Blend:
    """Per scenario, α ĝ₁ + (1 − α) ĝ₀: ĝ₁ = mean_s ∇J(x + σε_s) (first order, by
    backpropagation) and ĝ₀ the antithetic zeroth-order estimate, both of ∇J_σ on the same
    directions; α = v₀ / (v₀ + v₁) with v the trace of each one's sample covariance over
    the directions / `samples` (inverse-variance weighting, Suh et al. 2022), α = 0 where ĝ₁
    is not finite or its norm exceeds `outlier` times the batch's median.

    Arguments:
    - `sigma`, `samples` (≥ 2: a variance needs two): as in `ZerothOrder`.
    - `outlier`: the norm ratio past which a first-order estimate is not trusted.
    """

    sigma: float = 0.05
    samples: int = 4
    outlier: float = 10.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "sigma", number("Blend.sigma", self.sigma, positive=True))
        object.__setattr__(self, "samples", integer("Blend.samples", self.samples, low=2))
        object.__setattr__(self, "outlier", number("Blend.outlier", self.outlier, positive=True))

    def scenario_steps(self, batch: int, config: SimConfig) -> int:
        """The cost at x; value and gradient at x + σε and the cost at x − σε per sample."""
        return batch * config.n_steps * (1 + 2 * self.samples)

    def estimate(self, problem: CostProblem, risk, x, scenarios, key) -> Estimate:
        """`Estimate` of the batch, directions drawn from `key`."""
        eps = _directions(key, x, scenarios, self.samples)
        vg = jax.vmap(jax.vmap(jax.value_and_grad(problem.cost), in_axes=(0, None)))
        up, g1 = vg(x + self.sigma * eps, scenarios)
        down = _costs_at(problem, x - self.sigma * eps, scenarios)
        g0 = ((up - down) / (2 * self.sigma))[..., None] * eps

        def spread(g: Array) -> Array:  # trace of the covariance of the mean over samples
            return jnp.sum(jnp.var(g, axis=1, ddof=1), axis=-1) / self.samples

        m1, m0 = jnp.mean(g1, axis=1), jnp.mean(g0, axis=1)
        v1, v0 = spread(g1), spread(g0)
        norm = jnp.linalg.norm(m1, axis=-1)
        trusted = jnp.isfinite(norm) & jnp.isfinite(v1)
        median = jnp.nanmedian(jnp.where(trusted, norm, jnp.nan))
        trusted &= norm <= self.outlier * median
        alpha = jnp.where(trusted, v0 / jnp.maximum(v0 + v1, jnp.finfo(x.dtype).tiny), 0.0)
        grads = jnp.where(trusted[:, None], alpha[:, None] * m1, 0.0) + (1 - alpha)[:, None] * m0
        costs = jax.vmap(problem.cost, in_axes=(None, 0))(x, scenarios)
        return _estimate(costs, grads, alpha, risk, problem.scenario_clip)


ESTIMATORS = {
    "first-order": FirstOrder,
    "short-horizon": ShortHorizon,
    "zeroth-order": ZerothOrder,
    "blend": Blend,
}
"""The estimators by the name `parse_estimator` and `--estimator` give them."""

Estimator = FirstOrder | ShortHorizon | ZerothOrder | Blend


def parse_estimator(text: str) -> Estimator:
    """An estimator from `NAME[:FIELD=VALUE,...]`, e.g. `zeroth-order:sigma=0.1,samples=8`.

    Arguments:
    - `text`: a name of `ESTIMATORS`, then its dataclass fields (`antithetic=false`).

    Raises `ValueError` in one line naming what is wrong.
    """
    name, _, rest = str(text).partition(":")
    if name not in ESTIMATORS:
        raise ValueError(f"estimator: unknown {name!r}; known: {', '.join(ESTIMATORS)}")
    kind = ESTIMATORS[name]
    fields = {f.name: f for f in dataclasses.fields(kind)}
    values: dict[str, Any] = {}
    for item in rest.split(",") if rest else []:
        key, eq, raw = item.partition("=")
        if not eq or key not in fields or key in values:
            known = ", ".join(fields) or "none"
            raise ValueError(
                f"estimator {name}: expected FIELD=VALUE with FIELD one of {known} (each "
                f"once), got {item!r}"
            )
        values[key] = _field_value(name, key, raw, type(fields[key].default))
    return kind(**values)


def _field_value(name: str, key: str, raw: str, kind: type) -> Any:
    try:
        if kind is bool:
            return {"true": True, "false": False}[raw.lower()]
        value = kind(raw)
    except (ValueError, KeyError):
        raise ValueError(f"estimator {name}: {key}={raw!r} is not a {kind.__name__}") from None
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"estimator {name}: {key}={raw!r} is not finite")
    return value


def estimator_text(estimator: Estimator) -> str:
    """The `parse_estimator` text of `estimator` (its name and every field)."""
    name = {v: k for k, v in ESTIMATORS.items()}[type(estimator)]
    fields = dataclasses.fields(estimator)
    items = [f"{f.name}={getattr(estimator, f.name)!r}".lower() for f in fields]
    return name + (":" + ",".join(items) if items else "")
