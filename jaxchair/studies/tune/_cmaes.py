"""The gradient-free baseline: `cmaes_search`, CMA-ES (pycma) on log-gains, on the same
objective and the same budget of simulated scenario-steps as `tune`; a resumed search
rebuilds its strategy by replaying its stored generations.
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


def cmaes_search(
    model: Model,
    controller: Controller,
    *,
    budget: int,
    box: ScenarioBox = ScenarioBox(),  # noqa: B008 - frozen dataclasses: safe defaults
    objective: TuneObjective = TuneObjective(),  # noqa: B008
    risk: Callable[[Array], Array] | None = None,
    settings: TuneSettings = TuneSettings(),  # noqa: B008
    popsize: int | None = None,
    per_candidate: int | None = None,
    sigma0: float = 0.5,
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
    """The gradient-free baseline: CMA-ES (pycma) on log-gains, same objective and budget.

    Each generation evaluates `popsize` candidates with the exact law on one fresh batch of
    `per_candidate` scenarios (common random numbers; default 8: with fewer, the ranking of
    candidates over this box is mostly noise), and runs as many whole generations as
    `budget` allows, never more. Validation, selection and
    history are `tune`'s.

    Arguments:
    - `budget`: simulated training scenario-steps (e.g. a `tune` run's `scenario_steps`).
    - `popsize`: candidates per generation (default pycma's 4 + 3 ln n).
    - `per_candidate`: scenarios each candidate is judged on per generation.
    - `sigma0`: initial step size in log-gain units (0.5: about ×1.6).
    - `parameterization`: as in `tune` (default `LogGains(names)`; `sigma0` is in its units;
      `NetworkParams()` runs the diagonal CMA-ES, pycma's `CMA_diagonal`).
    - The rest as in `tune` (`settings.steps` is not used; the budget decides). A resumed
      search rebuilds the strategy by replaying its stored generations (`ask`, then `tell`
      the stored values), checking that each `ask` gives the stored candidates bit for bit.
    """
    started = time.perf_counter()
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
    steps = _cmaes_steps(s, budget, popsize, 8 if per_candidate is None else per_candidate, sigma0)
    bar = _progress(steps.iterations, progress, f"cma-es {controller.name}")
    return _run_search(
        s,
        steps,
        bar=bar,
        on_record=on_record,
        started=started,
        resume=resume,
        on_checkpoint=on_checkpoint,
    )


def _cmaes_steps(
    s: _Search, budget: int, popsize: int | None, per_candidate: int, sigma0: float
) -> _Steps:
    """`cmaes_search`'s moves: whole generations of candidates, each judged with the exact
    law on one fresh batch, as many as the budget allows (at least one)."""
    import cma  # pycma loads only for a baseline run

    x0 = np.asarray(s.param.init(s.controller, s.gains), dtype=np.float64)
    options = {"seed": s.settings.seed + 1, "verbose": -9}
    if popsize is not None:
        options["popsize"] = popsize
    if isinstance(s.param, NetworkParams):
        # A full covariance over a network's ~10^3 weights costs O(n^2) memory and O(n^3)
        # updates; the diagonal (separable) CMA-ES is O(n).
        options["CMA_diagonal"] = True
    es = cma.CMAEvolutionStrategy(x0, sigma0, options)
    lam = es.popsize
    steps_per_generation = lam * per_candidate * s.train_config.n_steps
    generations = budget // steps_per_generation
    if generations < 1:
        raise ValueError(
            f"cmaes_search: a budget of {budget} scenario-steps is less than one generation "
            f"({lam} candidates × {per_candidate} scenarios × {s.train_config.n_steps} steps)"
        )
    # Every generation's candidates and the values told: the state a resume replays (pycma
    # draws from NumPy's global generator, which its constructor seeds).
    told: dict[str, list] = {"candidates": [], "values": []}
    advance = _generation(s, es, per_candidate, told)

    def current() -> Array:
        return jnp.asarray(es.result.xfavorite if es.countiter else x0, s.dtype)

    def snapshot() -> dict[str, np.ndarray]:
        return {
            "candidates": np.asarray(told["candidates"], np.float64).reshape(-1, lam, x0.size),
            "values": np.asarray(told["values"], np.float64).reshape(-1, lam),
        }

    def restore(arrays: dict[str, np.ndarray], done: int) -> None:
        candidates, values = arrays.get("candidates"), arrays.get("values")
        if sorted(arrays) != ["candidates", "values"] or (
            candidates.shape != (done, lam, x0.size) or values.shape != (done, lam)
        ):
            raise ResumeError(f"the stored CMA-ES state is not {done} generations of {lam}")
        for g in range(done):
            asked = es.ask()
            if not np.array_equal(np.stack(asked), candidates[g]):
                raise ResumeError(
                    f"CMA-ES does not replay its stored generation {g} (another pycma or NumPy?)"
                )
            es.tell(asked, [float(v) for v in values[g]])
            told["candidates"].append(np.stack(asked))
            told["values"].append(np.asarray(values[g]))

    return _Steps(
        generations, steps_per_generation, current, advance, s.validator(), snapshot, restore
    )


def _generation(
    s: _Search, es: Any, per_candidate: int, told: dict[str, list]
) -> Callable[[int], dict[str, Any]]:
    """One CMA-ES generation: ask for candidates, cost each on the generation's fresh batch
    (a non-finite cost counts as the worst), tell the strategy their risks (and `told`)."""

    def candidate_costs(log_values: Array, scenarios: Scenario) -> Array:
        g = s.gains_of(log_values)
        return jax.vmap(
            lambda one: scenario_cost(
                s.model,
                s.controller,
                one,
                g,
                s.objective,
                s.train_config,
                s.settings.checkpoint_every,
                check_inputs=False,  # judged apart (`batch_validity`): the same bits when valid
            )[0]
        )(scenarios)

    population_costs = jax.jit(jax.vmap(candidate_costs, in_axes=(0, None)))
    valid_fn = batch_validity(s.controller, s.train_config)
    population_valid = jax.jit(
        jax.vmap(
            lambda x, sc: valid_fn(s.gains_of(x), sc),
            in_axes=(0, None),
        )
    )

    draw = s.sampler(per_candidate)

    train_key = jax.random.fold_in(jax.random.PRNGKey(s.settings.seed), 2)

    def advance(generation: int) -> dict[str, Any]:
        candidates = es.ask()
        scenarios = draw(jax.random.fold_in(train_key, generation))
        x = jnp.asarray(np.stack(candidates), s.dtype)
        costs = np.asarray(population_costs(x, scenarios))
        # An invalid scenario (`scenario_cost`) costs NaN: the worst, as a non-finite one.
        costs = np.where(np.asarray(population_valid(x, scenarios)), costs, np.nan)
        finite = np.isfinite(costs)
        worst = np.max(costs[finite]) if finite.any() else 0.0
        values = [
            float(s.risk(jnp.asarray(np.where(f, c, worst))))
            for c, f in zip(costs, finite, strict=True)
        ]
        es.tell(candidates, values)
        told["candidates"].append(np.stack(candidates))
        told["values"].append(np.asarray(values, np.float64))
        return {"objective": float(np.min(values)), "dropped": int(np.sum(~finite))}

    return advance
