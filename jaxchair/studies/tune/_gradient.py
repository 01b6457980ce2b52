"""The gradient search: `tune` refines gains by an optimizer step (optax, Adam by default)
on the batch gradient through the simulator, on fresh scenarios each step.

A controller whose law is not differentiable (HSMC's sign) is trained through a smooth
stand-in that the caller names (`train_controller`); validation and every reported number
use the exact law.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from jaxchair.control import Controller
from jaxchair.physics import TABLE_2, Model, PhysicalParams
from jaxchair.sim import Scenario, SimConfig
from jaxchair.studies.tune._box import ScenarioBox
from jaxchair.studies.tune._estimators import (
    Blend,
    CostProblem,
    Estimator,
    FirstOrder,
    ShortHorizon,
    ZerothOrder,
)
from jaxchair.studies.tune._gains import batch_value_and_grad, default_optimizer
from jaxchair.studies.tune._objective import TuneObjective, batch_validity, scenario_cost
from jaxchair.studies.tune._params import FlatParams, LogGains, NetworkParams
from jaxchair.studies.tune._search import (
    ResumeError,
    SearchState,
    TuneResult,
    TuneSettings,
    _progress,
    _run_search,
    _Search,
    _Steps,
)


def tune(
    model: Model,
    controller: Controller,
    *,
    box: ScenarioBox = ScenarioBox(),  # noqa: B008 - frozen dataclasses: safe defaults
    objective: TuneObjective = TuneObjective(),  # noqa: B008
    risk: Callable[[Array], Array] | None = None,
    settings: TuneSettings = TuneSettings(),  # noqa: B008
    optimizer: Any = None,
    gains: Any = None,
    names: tuple[str, ...] | None = None,
    train_controller: Controller | None = None,
    config: SimConfig = SimConfig(),
    train_config: SimConfig | None = None,
    nominal: PhysicalParams = TABLE_2,
    dtype: Any = None,
    progress: bool = False,
    on_record: Callable[[dict, dict | None], None] | None = None,
    resume: SearchState | None = None,
    on_checkpoint: Callable[[SearchState], None] | None = None,
    estimator: Estimator | None = None,
    parameterization: LogGains | FlatParams | NetworkParams | None = None,
) -> TuneResult:
    """Refine `controller`'s gains by gradient descent through the simulator.

    Arguments:
    - `model`, `controller`: the plant and the exact law every validation uses.
    - `box`: the scenario distribution; each step draws `settings.batch` fresh scenarios.
    - `objective`, `risk`: the per-scenario cost and its aggregate (default `mean_risk()`).
    - `settings`: steps, batch sizes, validation cadence, early stopping, seed.
    - `optimizer`: an optax `GradientTransformation` on log-gains (default
      `default_optimizer(steps=settings.steps)`: clipped Adam, cosine schedule).
    - `gains`: the starting gains (default the paper's); `names`: those to tune (default all),
      in log space: `LogGains(names)`.
    - `train_controller`: the law differentiated (default `controller`); for HSMC pass
      `hsmc(switching=smooth_sign(w))`. It must take the same gains.
    - `config`: horizon and step of validation (and of training unless `train_config`).
    - `train_config`: a cheaper training horizon, e.g. `SimConfig(T=10)`; validation keeps
      `config`, so what is reported is never judged on the shorter horizon.
    - `nominal`, `dtype`: the controller's model parameters, float type.
    - `progress`: a tqdm bar on stderr.
    - `on_record(record, best)`: called after each step (e.g. to save the history).
    - `on_checkpoint(state)`: called after each step with the `SearchState` (log-gains,
      optimizer state, history) that `resume=` continues from: a search resumed with the
      same arguments gives the gains and history (but `seconds`) of one never interrupted.
    - `estimator`: how a batch gives the step's gradient (`FirstOrder()`, the default: the
      exact gradient through the rollout; `ShortHorizon`, `ZerothOrder`, `Blend`). Each
      step draws its estimator's key from `settings.seed` and the step index, so a resumed
      search repeats it; `scenario_steps` counts what the estimator simulates.
    - `parameterization`: what the optimizer moves (`LogGains(names)`, the default;
      `FlatParams()` for any pytree of float gains; `NetworkParams()` for a policy's
      network alone, its base weights fixed); give it or `names`, not both.
    """
    started = time.perf_counter()
    estimator = FirstOrder() if estimator is None else estimator
    if not isinstance(estimator, (FirstOrder, *_OTHER_ESTIMATORS)):
        raise ValueError(
            f"estimator: expected FirstOrder(), ShortHorizon(...), ZerothOrder(...) or "
            f"Blend(...), got {type(estimator).__name__}"
        )
    s = _Search.of(
        model,
        controller,
        box,
        objective,
        risk,
        settings,
        gains,
        names,
        config,
        train_config,
        nominal,
        dtype,
        parameterization,
    )
    train_controller = controller if train_controller is None else train_controller
    if train_controller.gains_type is not controller.gains_type:
        raise ValueError("train_controller must take the same gains type as controller")
    optimizer = default_optimizer(steps=settings.steps) if optimizer is None else optimizer
    steps = _gradient_steps(s, train_controller, optimizer, estimator)
    bar = _progress(settings.steps, progress, f"tune {controller.name}")
    return _run_search(
        s,
        steps,
        bar=bar,
        on_record=on_record,
        started=started,
        resume=resume,
        on_checkpoint=on_checkpoint,
    )


def _gradient_steps(
    s: _Search, train_controller: Controller, optimizer: Any, estimator: Estimator
) -> _Steps:
    """`tune`'s moves: one optimizer step on the batch gradient (as `estimator` gives it) of
    the law trained through, on fresh scenarios each step."""

    def cost(log_values: Array, scenario: Scenario):
        g = s.gains_of(log_values)
        c, _ = scenario_cost(
            s.model,
            train_controller,
            scenario,
            g,
            s.objective,
            s.train_config,
            s.settings.checkpoint_every,
            check_inputs=False,  # judged apart (`batch_validity`): the same bits when valid
        )
        return c

    value_and_grad = jax.jit(batch_value_and_grad(cost, s.risk, s.settings.scenario_clip))
    valid_fn = batch_validity(s.controller, s.train_config)
    validity = jax.jit(lambda x, sc: valid_fn(s.gains_of(x), sc))
    masked: list[Callable] = []  # compiled only for a batch that holds an invalid scenario

    def masked_value_and_grad(log_values: Array, scenarios: Scenario, valid: Array) -> Any:
        if not masked:

            def checked(x: Array, pair: tuple[Scenario, Array]) -> Array:
                return jnp.where(pair[1], cost(x, pair[0]), jnp.nan)

            risk, clip = s.risk, s.settings.scenario_clip
            masked.append(jax.jit(batch_value_and_grad(checked, risk, clip)))
        return masked[0](log_values, (scenarios, valid))

    draw = s.sampler(s.settings.batch)

    validate = s.validator()
    state = {"params": s.initial()}
    state["opt"] = optimizer.init(state["params"])
    train_key = jax.random.fold_in(jax.random.PRNGKey(s.settings.seed), 0)
    estimate = (
        None if isinstance(estimator, FirstOrder) else _estimate(s, train_controller, estimator)
    )
    estimator_key = jax.random.fold_in(jax.random.PRNGKey(s.settings.seed), 3)

    def advance(step: int) -> dict[str, Any]:
        scenarios = draw(jax.random.fold_in(train_key, step))
        if estimate is not None:  # judges the inputs in its own cost (NaN: dropped)
            out = estimate(state["params"], scenarios, jax.random.fold_in(estimator_key, step))
        elif bool(jnp.all(valid := validity(state["params"], scenarios))):
            out = value_and_grad(state["params"], scenarios)
        else:  # an invalid scenario is dropped, as a non-finite one is
            out = masked_value_and_grad(state["params"], scenarios, valid)
        updates, state["opt"] = optimizer.update(out.grad, state["opt"], state["params"])
        state["params"] = state["params"] + updates
        return {
            "objective": float(out.value),
            "dropped": int(out.n_dropped),
            "grad_norm": float(jnp.linalg.norm(out.grad)),
        }

    def snapshot() -> dict[str, np.ndarray]:
        leaves = jax.tree_util.tree_leaves(state["opt"])
        return {"params": np.asarray(state["params"])} | {
            f"opt_{k:03d}": np.asarray(leaf) for k, leaf in enumerate(leaves)
        }

    def restore(arrays: dict[str, np.ndarray], done: int) -> None:
        leaves, treedef = jax.tree_util.tree_flatten(state["opt"])
        names = ["params", *(f"opt_{k:03d}" for k in range(len(leaves)))]
        if sorted(arrays) != sorted(names):
            raise ResumeError("the stored optimizer state is not this optimizer's")
        for name, like in zip(names, [state["params"], *leaves], strict=True):
            a = arrays[name]
            if a.shape != like.shape or a.dtype != like.dtype:
                raise ResumeError(f"the stored {name} is {a.dtype}{list(a.shape)}")
        state["params"] = jnp.asarray(arrays["params"])
        stored = [jnp.asarray(arrays[n]) for n in names[1:]]
        state["opt"] = jax.tree_util.tree_unflatten(treedef, stored)

    steps_per_iteration = estimator.scenario_steps(s.settings.batch, s.train_config)
    return _Steps(
        s.settings.steps,
        steps_per_iteration,
        lambda: state["params"],
        advance,
        validate,
        snapshot,
        restore,
    )


def _estimate(s: _Search, train_controller: Controller, estimator: Estimator) -> Callable:
    """`(x, scenarios, key) -> Estimate` of a non-default estimator, jitted: its cost judges
    each scenario's inputs in the same program (NaN where they are not a chair)."""

    def cost(x: Array, scenario: Scenario) -> Array:
        return scenario_cost(
            s.model,
            train_controller,
            scenario,
            s.gains_of(x),
            s.objective,
            s.train_config,
            s.settings.checkpoint_every,
        )[0]

    problem = CostProblem(
        cost,
        s.model,
        train_controller,
        s.objective,
        s.train_config,
        s.gains_of,
        s.settings.checkpoint_every,
        s.settings.scenario_clip,
    )
    return jax.jit(lambda x, sc, key: estimator.estimate(problem, s.risk, x, sc, key))


_OTHER_ESTIMATORS = (ShortHorizon, ZerothOrder, Blend)
