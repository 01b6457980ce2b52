"""The JAX evolution strategies beside CMA-ES: `evosax_search`, OpenAI-ES, SNES or PGPE
(evosax, loaded only when such a search runs) on the same objective, box and budget of
simulated scenario-steps as `tune`; its strategy state is a pytree, checkpointed leaf by
leaf like the optimizer's, so a resumed search goes on to the uninterrupted result.
"""

from __future__ import annotations

import math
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
from jaxchair.studies.tune._objective import TuneObjective, scenario_cost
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

EVOSAX_METHODS = ("openes", "snes", "pgpe")
"""The evolution strategies `evosax_search` runs (`jaxchair tune --baseline`)."""


def evosax_search(
    model: Model,
    controller: Controller,
    *,
    budget: int,
    method: str = "openes",
    box: ScenarioBox = ScenarioBox(),  # noqa: B008 - frozen dataclasses: safe defaults
    objective: TuneObjective = TuneObjective(),  # noqa: B008
    risk: Callable[[Array], Array] | None = None,
    settings: TuneSettings = TuneSettings(),  # noqa: B008
    popsize: int | None = None,
    per_candidate: int | None = None,
    sigma0: float = 0.5,
    learning_rate: float = 0.05,
    gains: Any = None,
    names: tuple[str, ...] | None = None,
    config: SimConfig = SimConfig(),
    train_config: SimConfig | None = None,
    nominal: PhysicalParams = TABLE_2,
    dtype: Any = None,
    progress: bool = False,
    on_record: Callable[[dict, dict | None], None] | None = None,
    resume: SearchState | None = None,
    on_checkpoint: Callable[[SearchState], None] | None = None,
    parameterization: LogGains | FlatParams | NetworkParams | None = None,
) -> TuneResult:
    """An evosax evolution strategy on the search variables, same objective and budget.

    Each generation evaluates the population (in one vmapped batch, the exact law) on one
    fresh batch of `per_candidate` scenarios (common random numbers; default 8), and runs
    as many whole generations as `budget` allows. Validation, selection and history are
    `tune`'s; the search's point is the strategy's mean.

    Arguments:
    - `budget`: simulated training scenario-steps (e.g. a `tune` run's `scenario_steps`).
    - `method`: `"openes"` (OpenAI-ES, Adam at `learning_rate` on its gradient estimate),
      `"snes"` (separable NES, its natural-gradient rates) or `"pgpe"` (ClipUp, evosax's
      rates).
    - `popsize`: candidates per generation (default 4 + 3 ln n, rounded up to even: the
      antithetic strategies pair them).
    - `sigma0`: the initial standard deviation, in the search variables' units.
    - The rest as in `cmaes_search`. A resumed search restores the strategy's state (a
      pytree, stored leaf by leaf) and draws each generation's key from `settings.seed`
      and its index, as the uninterrupted one does.
    """
    started = time.perf_counter()
    if method not in EVOSAX_METHODS:
        raise ValueError(f"evosax_search: unknown method {method!r}; known: {EVOSAX_METHODS}")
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
    per_candidate = 8 if per_candidate is None else per_candidate
    steps = _evosax_steps(s, budget, method, popsize, per_candidate, sigma0, learning_rate)
    bar = _progress(steps.iterations, progress, f"{method} {controller.name}")
    return _run_search(
        s,
        steps,
        bar=bar,
        on_record=on_record,
        started=started,
        resume=resume,
        on_checkpoint=on_checkpoint,
    )


def _strategy(method: str, popsize: int, x0: Array, sigma0: float, learning_rate: float):
    """The evosax strategy and its parameters, `sigma0` as the initial deviation."""
    try:
        import optax
        from evosax.algorithms import PGPE, SNES, Open_ES
    except ImportError:
        raise ImportError("evosax_search needs evosax: pip install 'jaxchair[train]'") from None
    if method == "openes":
        es = Open_ES(
            popsize,
            x0,
            optimizer=optax.adam(learning_rate),
            std_schedule=optax.constant_schedule(sigma0),
        )
        return es, es.default_params
    es = (SNES if method == "snes" else PGPE)(popsize, x0)
    return es, es.default_params.replace(std_init=sigma0)


def _evosax_steps(
    s: _Search,
    budget: int,
    method: str,
    popsize: int | None,
    per_candidate: int,
    sigma0: float,
    learning_rate: float,
) -> _Steps:
    """`evosax_search`'s moves: whole generations, as many as the budget allows (≥ 1)."""
    x0 = s.initial()
    lam = popsize or 4 + int(3 * math.log(x0.size))
    lam += lam % 2
    steps_per_generation = lam * per_candidate * s.train_config.n_steps
    generations = budget // steps_per_generation
    if generations < 1:
        raise ValueError(
            f"evosax_search: a budget of {budget} scenario-steps is less than one generation "
            f"({lam} candidates × {per_candidate} scenarios × {s.train_config.n_steps} steps)"
        )
    es, params = _strategy(method, lam, x0, sigma0, learning_rate)
    root = jax.random.fold_in(jax.random.PRNGKey(s.settings.seed), 4)
    state = {"es": es.init(jax.random.fold_in(root, 0), x0, params)}
    values = _population_values(s, per_candidate)
    ask, tell = jax.jit(es.ask), jax.jit(es.tell)

    def advance(generation: int) -> dict[str, Any]:
        key = jax.random.fold_in(jax.random.fold_in(root, 1), generation)
        ask_key, tell_key, batch_key = jax.random.split(key, 3)
        population, state["es"] = ask(ask_key, state["es"], params)
        fitness, dropped = values(population.astype(s.dtype), batch_key)
        state["es"], _ = tell(tell_key, population, fitness, state["es"], params)
        return {"objective": float(jnp.min(fitness)), "dropped": int(dropped)}

    def snapshot() -> dict[str, np.ndarray]:
        leaves = jax.tree_util.tree_leaves(state["es"])
        return {f"es_{k:03d}": np.asarray(leaf) for k, leaf in enumerate(leaves)}

    def restore(arrays: dict[str, np.ndarray], done: int) -> None:
        leaves, treedef = jax.tree_util.tree_flatten(state["es"])
        names = [f"es_{k:03d}" for k in range(len(leaves))]
        if sorted(arrays) != names:
            raise ResumeError(f"the stored state is not this {method} strategy's")
        for name, like in zip(names, leaves, strict=True):
            a, like = arrays[name], np.asarray(like)
            if a.shape != like.shape or a.dtype != like.dtype:
                raise ResumeError(f"the stored {name} is {a.dtype}{list(a.shape)}")
        restored = [jnp.asarray(arrays[n]) for n in names]
        state["es"] = jax.tree_util.tree_unflatten(treedef, restored)
        if int(state["es"].generation_counter) != done:
            raise ResumeError(f"the stored {method} state is not after {done} generations")

    return _Steps(
        generations,
        steps_per_generation,
        lambda: es.get_mean(state["es"]).astype(s.dtype),
        advance,
        s.validator(),
        snapshot,
        restore,
    )


def _population_values(s: _Search, per_candidate: int) -> Callable:
    """`(population, key) -> (risk per candidate, dropped runs)` on one fresh batch drawn
    from `key`, jitted: an invalid or non-finite run counts as the batch's worst."""

    def candidate_costs(x: Array, scenarios: Scenario) -> Array:
        g = s.gains_of(x)
        return jax.vmap(
            lambda one: scenario_cost(
                s.model,
                s.controller,
                one,
                g,
                s.objective,
                s.train_config,
                s.settings.checkpoint_every,
            )[0]  # inputs judged in the program: NaN where not a chair
        )(scenarios)

    draw = s.sampler(per_candidate)

    def values(population: Array, key: Array) -> tuple[Array, Array]:
        costs = jax.vmap(candidate_costs, in_axes=(0, None))(population, draw(key))
        finite = jnp.isfinite(costs)
        worst = jnp.max(jnp.where(finite, costs, -jnp.inf))
        filled = jnp.where(finite, costs, jnp.where(jnp.any(finite), worst, 0.0))
        return jax.vmap(s.risk)(filled), jnp.sum(~finite)

    return jax.jit(values)
