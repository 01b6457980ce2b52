"""The search loop both searches share: settings, validation with the exact law on a fixed
batch, selection of the best gains, early stopping, and the state a search resumes from.

`_run_search` drives a search's moves (`_Steps`: the gradient's in `_gradient.py`,
CMA-ES's in `_cmaes.py`): validate on schedule, step, record, keep the best by the target
verdict's validated fraction within limits (`selection_key`), stop early; it hands its
`SearchState` to `on_checkpoint` after every iteration and goes on from one (`resume=`).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from jaxchair._validate import MAX_INT, MAX_SEED, integer, number
from jaxchair.control import Controller
from jaxchair.physics import Model, PhysicalParams
from jaxchair.sim import Scenario, SimConfig
from jaxchair.studies.tune._box import ScenarioBox, batch_devices, batch_sampler
from jaxchair.studies.tune._objective import (
    TuneObjective,
    batch_validity,
    evaluate_fn,
    within_torque_limits,
)
from jaxchair.studies.tune._params import FlatParams, LogGains, NetworkParams
from jaxchair.studies.tune._risk import mean_risk


@dataclasses.dataclass(frozen=True)
class TuneSettings:
    """How a search runs (both `tune` and `cmaes_search`).

    Arguments:
    - `steps`: optimiser steps (gradient) or generations (CMA-ES: derived from the budget).
    - `batch`: training scenarios per step, drawn afresh each step from the box.
    - `validation`: held-out validation scenarios (one fixed batch, exact law).
    - `eval_every`: validate every this many steps (and at the last).
    - `patience`: stop after this many validations without improvement (0: never).
    - `seed`: the root of every key (training batches, validation batch, CMA-ES).
    - `checkpoint_every`: steps per `jax.checkpoint` segment (default ≈ √N).
    - `scenario_clip`: per-scenario gradient clipping at this multiple of the batch's
      median norm (see `batch_value_and_grad`); `None` for the plain gradient.
    """

    steps: int = 60
    batch: int = 64
    validation: int = 256
    eval_every: int = 5
    patience: int = 0
    seed: int = 0
    checkpoint_every: int | None = None
    scenario_clip: float | None = 3.0

    def __post_init__(self) -> None:
        if self.scenario_clip is not None:
            clip = number("TuneSettings.scenario_clip", self.scenario_clip, positive=True)
            object.__setattr__(self, "scenario_clip", clip)
        for name, low in (("steps", 1), ("batch", 1), ("validation", 1), ("eval_every", 1)):
            object.__setattr__(
                self, name, integer(f"TuneSettings.{name}", getattr(self, name), low=low)
            )
        for name, high in (("patience", MAX_INT), ("seed", MAX_SEED)):
            value = integer(f"TuneSettings.{name}", getattr(self, name), high=high)
            object.__setattr__(self, name, value)
        if self.checkpoint_every is not None:
            every = integer("TuneSettings.checkpoint_every", self.checkpoint_every, low=1)
            object.__setattr__(self, "checkpoint_every", every)


class TuneResult(NamedTuple):
    """What a search found and how it got there.

    - `gains`: the best gains by validation (the target verdict's within-limits fraction,
      `selection_key`, then objective), as the controller's gains pytree.
    - `best`: the history record of those gains.
    - `history`: one dict per step (objective, gains; validation numbers where evaluated).
    - `scenario_steps`: simulated training scenario-steps (the budget; validation excluded).
    - `seconds`: wall time, compilation included.
    """

    gains: Any
    best: dict
    history: list[dict]
    scenario_steps: int
    seconds: float


class _Validator:
    """The fixed validation batch and the exact-law evaluation, compiled once."""

    def __init__(self, model, controller, objective, config, settings, draw):
        key = jax.random.fold_in(jax.random.PRNGKey(settings.seed), 1)
        self.scenarios = draw(key)
        self.objective = objective
        self.run = jax.jit(evaluate_fn(model, controller, objective, config, check_inputs=False))
        self.valid = jax.jit(batch_validity(controller, config))

    def __call__(self, gains: Any, risk: Callable[[Array], Array]) -> dict[str, float]:
        costs, metrics, _ = self.run(gains, self.scenarios)
        # An invalid scenario (`scenario_cost`) costs NaN and passes no verdict.
        valid = np.asarray(self.valid(gains, self.scenarios))
        costs = np.where(valid, np.asarray(costs), np.nan)
        finite = np.isfinite(costs)
        filled = np.where(finite, costs, np.nanmax(np.where(finite, costs, -np.inf)))
        torque_ok = np.asarray(within_torque_limits(metrics, self.objective))
        balanced = np.asarray(metrics.balanced) & valid
        tracking = np.asarray(metrics.tracking) & valid
        # Both verdicts whatever the target verdict: a report shows tracking beside balanced.
        return {
            "val_objective": float(risk(jnp.asarray(filled))),
            "val_balanced_within_limits": float(np.mean(balanced & torque_ok)),
            "val_tracking_within_limits": float(np.mean(tracking & torque_ok)),
            "val_balanced": float(np.mean(balanced)),
            "val_tracking": float(np.mean(tracking)),
            "val_fell": float(np.mean(np.asarray(metrics.fell) & valid)),
        }


def selection_key(objective: TuneObjective) -> str:
    """The validation number a search keeps its best gains by: the validated fraction of
    the target verdict within limits (`val_balanced_within_limits`, `val_tracking_...`).

    Arguments:
    - `objective`: its `verdict`.
    """
    return f"val_{objective.verdict}_within_limits"


def _better(record: dict, best: dict | None, key: str) -> bool:
    if best is None:
        return True
    return (record[key], -record["val_objective"]) > (best[key], -best["val_objective"])


def _progress(total: int, enabled: bool, desc: str):
    from tqdm import tqdm

    return tqdm(total=total, disable=not enabled, desc=desc, unit="step", leave=False)


class _Search(NamedTuple):
    """What both searches share: the plant, the exact law, the gains to tune, the scenario
    box, the objective and the horizons, with every default filled in."""

    model: Model
    controller: Controller
    box: ScenarioBox
    objective: TuneObjective
    risk: Callable[[Array], Array]
    settings: TuneSettings
    gains: Any
    names: tuple[str, ...]
    config: SimConfig
    train_config: SimConfig
    nominal: PhysicalParams
    dtype: Any
    param: LogGains | FlatParams | NetworkParams = LogGains()

    @classmethod
    def of(
        cls,
        model: Model,
        controller: Controller,
        box: ScenarioBox,
        objective: TuneObjective,
        risk: Callable[[Array], Array] | None,
        settings: TuneSettings,
        gains: Any,
        names: tuple[str, ...] | None,
        config: SimConfig,
        train_config: SimConfig | None,
        nominal: PhysicalParams,
        dtype: Any,
        parameterization: LogGains | FlatParams | NetworkParams | None = None,
    ) -> _Search:
        """The searches' defaults: mean risk, the paper's gains, all of them (in log
        space: `LogGains(names)`), the validation horizon for training, JAX's default
        float."""
        risk = mean_risk() if risk is None else risk
        gains = controller.default_gains if gains is None else gains
        if parameterization is None:
            parameterization = LogGains(None if names is None else tuple(names))
        elif names is not None:
            raise ValueError("give the gains to tune as names or as a parameterization, not both")
        if not isinstance(parameterization, (LogGains, FlatParams, NetworkParams)):
            raise ValueError(
                f"parameterization: expected LogGains(...), FlatParams() or NetworkParams(), got "
                f"{type(parameterization).__name__}"
            )
        param = parameterization.resolve(controller)
        names = param.names if isinstance(param, LogGains) else ()
        dtype = jnp.result_type(float) if dtype is None else dtype
        train_config = config if train_config is None else train_config
        fields = (model, controller, box, objective, risk, settings, gains, names, config)
        return cls(*fields, train_config, nominal, dtype, param)

    def gains_of(self, x: Array) -> Any:
        """The gains pytree of the search variables `x` (traceable)."""
        return self.param.gains(self.controller, self.gains, x)

    def initial(self) -> Array:
        """The search variables of the starting gains, in the search's dtype."""
        return jnp.asarray(self.param.init(self.controller, self.gains)).astype(self.dtype)

    def sampler(self, n: int) -> Callable[[Array], Scenario]:
        """`key -> n scenarios` of the box, laid out over the devices this controller's
        batches may use (`batch_devices`: one CPU device for a controller with `prepare`)."""
        devices = batch_devices(self.controller)
        return batch_sampler(self.model, self.box, n, self.nominal, self.dtype, devices)

    def validator(self) -> Callable[[Any], dict[str, float]]:
        """Validation of gains with the exact law on the fixed batch (compiled once)."""
        s = self
        draw = s.sampler(s.settings.validation)
        validate = _Validator(s.model, s.controller, s.objective, s.config, s.settings, draw)
        return lambda g: validate(g, s.risk)


class ResumeError(ValueError):
    """A `SearchState` this search cannot go on from (another search's, or damaged)."""


class SearchState(NamedTuple):
    """Where a search stands after some iterations: enough to continue it and get, bit for
    bit, what an uninterrupted search gets (`tune(..., resume=)`, `cmaes_search`'s too).

    - `history`: the records so far (`TuneResult.history`, one per iteration done).
    - `best`: the index in `history` of the best validated record (None before the first).
    - `stale`: validations since the best one (for `TuneSettings.patience`).
    - `arrays`: the search's own state, by name: the log-gains and the optimizer's state
      (`tune`), or every generation's candidates and their values (`cmaes_search`, which
      rebuilds its strategy by replaying them).
    """

    history: list[dict]
    best: int | None
    stale: int
    arrays: dict[str, np.ndarray]


class _Steps(NamedTuple):
    """A search's moves, for `_run_search`: how many, the scenario-steps each simulates,
    the log-gains now (`current()`), one move (`advance(i)`), validation, and its state as
    arrays (`snapshot()`) and back (`restore(arrays, moves_done)`)."""

    iterations: int
    steps_per_iteration: int
    current: Callable[[], Array]
    advance: Callable[[int], dict[str, Any]]
    validate: Callable[[Any], dict[str, float]]
    snapshot: Callable[[], dict[str, np.ndarray]]
    restore: Callable[[dict[str, np.ndarray], int], None]


def _check_resume(state: SearchState, iterations: int) -> None:
    """Refuse a `SearchState` that cannot be this search's (before restoring it)."""
    n = len(state.history)
    if not 1 <= n <= iterations + 1:
        raise ResumeError(f"{n} records, expected 1 to {iterations + 1}")
    if [r.get("step") for r in state.history] != list(range(n)):
        raise ResumeError("the history's steps are not 0, 1, 2, ...")
    if state.best is not None and not (0 <= state.best < n):
        raise ResumeError(f"best record {state.best} is not in the history")
    if not isinstance(state.stale, int) or state.stale < 0:
        raise ResumeError(f"stale must be a count, got {state.stale!r}")


def _run_search(
    s: _Search,
    steps: _Steps,
    *,
    bar: Any,
    on_record: Callable[[dict, dict | None], None] | None,
    started: float,
    resume: SearchState | None = None,
    on_checkpoint: Callable[[SearchState], None] | None = None,
) -> TuneResult:
    """The loop both searches share: validate on schedule, step, record, keep the best,
    stop early; `steps.current()` gives the log-gains now, `steps.advance(i)` takes step `i`.
    From `resume` it goes on where that state stopped; `on_checkpoint` gets the state after
    every iteration."""
    controller, settings, iterations = s.controller, s.settings, steps.iterations
    key = selection_key(s.objective)
    history: list[dict] = []
    best_index: int | None = None
    stale = 0
    if resume is not None:
        _check_resume(resume, iterations)
        history = [dict(r) for r in resume.history]
        best_index, stale = resume.best, resume.stale
        steps.restore(resume.arrays, min(len(history), iterations))
        started -= history[-1].get("seconds", 0.0)  # seconds keep counting from the stop
        bar.update(min(len(history), iterations))
    best = None if best_index is None else history[best_index]
    i = len(history)
    while i <= iterations and not (settings.patience and stale >= settings.patience):
        now = s.gains_of(steps.current())
        evaluate = i % settings.eval_every == 0 or i == iterations
        # Only a validated record can be kept as best: the others may record less.
        record: dict[str, Any] = {"step": i, "gains": s.param.record(now, evaluate)}
        if evaluate:
            record.update(steps.validate(now))
        if i < iterations:
            record.update(steps.advance(i))
        record["scenario_steps"] = min(i + 1, iterations) * steps.steps_per_iteration
        record["seconds"] = time.perf_counter() - started
        history.append(record)
        if evaluate:
            if _better(record, best, key):
                best, best_index, stale = record, i, 0
            else:
                stale += 1
        if on_record is not None:
            on_record(record, best)
        if on_checkpoint is not None:
            on_checkpoint(SearchState(list(history), best_index, stale, steps.snapshot()))
        bar.update(1 if i < iterations else 0)
        bar.set_postfix(obj=f"{record.get('objective', float('nan')):.3g}", val=f"{best[key]:.2f}")
        i += 1
    bar.close()
    assert best is not None
    return TuneResult(
        gains=s.param.from_record(controller, s.gains, best["gains"]),
        best=best,
        history=history,
        scenario_steps=history[-1]["scenario_steps"],
        seconds=time.perf_counter() - started,
    )
