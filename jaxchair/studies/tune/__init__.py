"""Gain refinement by gradient descent through the simulator (and a gradient-free baseline).

The pieces are pure functions, composed by `tune`, one concern per module:

- Risk measures (`_risk.py`): `mean_risk`, `cvar_risk`, `softmax_risk` aggregate the
  per-scenario costs of a batch into one number (`parse_risk` reads `cvar:0.8`).
- The objective (`_objective.py`): `TuneObjective`, what a run costs (tracking, energy,
  torque limits, falls, pendulum range), per unit time so the weights compare;
  `scenario_cost`, one run's cost, as a `lax.scan` of checkpointed segments of the closed
  loop, so a 20 s, 1 kHz gradient keeps O(√N) steps of residuals instead of N; the verdict
  aimed for and selected by, SPEC's `balanced` or `tracking` (`tracking_cost`).
- The box (`_box.py`): `ScenarioBox`, the distribution scenarios are drawn from (θ_b0,
  Δm_b, ω_d, plant parameters, a `Realism` with push ranges), `sample_box` with explicit
  `jax.random` keys, and `scenarios_from_inputs`, tune's one scenario builder.
- Log-gains and the step (`_gains.py`): `log_gains` / `gains_from_log` (gains stay
  positive, a step changes each by a relative amount); `batch_value_and_grad`,
  per-scenario values and gradients (vmapped), so a scenario whose gradient is not finite
  is dropped and counted rather than turning the batch's into NaN; `default_optimizer`.
- The search loop (`_search.py`): validation, selection, early stopping, `SearchState`.
- What a search moves (`_params.py`): `LogGains(names)` (the default), `FlatParams()`
  (any pytree of float gains, raveled) or `NetworkParams()` (a policy's network alone, its
  base LQI weights fixed: what `TuneJob` trains for `policy_cm` / `policy_pm`).
- Gradient estimators (`_estimators.py`), `tune(..., estimator=)`: `FirstOrder()` (the
  default), `ShortHorizon`, `ZerothOrder`, `Blend`; each counts the scenario-steps it
  simulates; `parse_estimator` reads `--estimator`'s text.
- `tune` (`_gradient.py`: optax, Adam by default), `cmaes_search` (`_cmaes.py`: pycma) and
  `evosax_search` (`_evosax.py`: OpenAI-ES, SNES, PGPE; evosax loads only then), on the
  same objective and the same budget of simulated scenario-steps; each hands its
  `SearchState` to `on_checkpoint` after every step and goes on from one (`resume=`) to the
  uninterrupted result.
- The `jaxchair tune` job: `TuneJob` (`_job.py`), its folder on the durable-run layer
  (`tune_rules`, `tune_inventory`: `job.json` is its run file) and checkpoints
  (`_folder.py`), and `run_tune_job` with its report (`_run.py`).

A controller whose law is not differentiable (HSMC's sign) is trained through a smooth
stand-in that the caller names (`train_controller`); validation and every reported number
use the exact law.
"""

from jaxchair.studies.tune._box import (
    NOISE_INDEX,
    ScenarioBox,
    batch_sampler,
    central_objects,
    realism_table,
    sample_box,
    scenarios_from_inputs,
)
from jaxchair.studies.tune._cmaes import cmaes_search
from jaxchair.studies.tune._estimators import (
    ESTIMATORS,
    Blend,
    CostProblem,
    Estimate,
    FirstOrder,
    ShortHorizon,
    ZerothOrder,
    estimator_text,
    parse_estimator,
    window_scenario,
)
from jaxchair.studies.tune._evosax import EVOSAX_METHODS, evosax_search
from jaxchair.studies.tune._folder import (
    CHECKPOINT_FORMAT,
    CHECKPOINT_VERSION,
    CHECKPOINTS,
    HELDOUT_LABELS,
    JOB_FILE,
    canonical_job,
    check_out_folder,
    job_difference,
    job_fingerprint,
    tune_inventory,
    tune_rules,
)
from jaxchair.studies.tune._gains import (
    BatchValue,
    batch_value_and_grad,
    default_optimizer,
    gains_from_log,
    log_gains,
)
from jaxchair.studies.tune._gradient import tune
from jaxchair.studies.tune._job import TuneJob, check_tune_memory, heldout_fraction
from jaxchair.studies.tune._objective import (
    TUNE_VERDICTS,
    TuneObjective,
    batch_validity,
    evaluate_fn,
    peak_torque_cost,
    running_cost,
    scenario_cost,
    tracking_cost,
    within_limits,
    within_torque_limits,
)
from jaxchair.studies.tune._params import FlatParams, LogGains, NetworkParams
from jaxchair.studies.tune._risk import RISKS, cvar_risk, mean_risk, parse_risk, softmax_risk
from jaxchair.studies.tune._run import report_markdown, run_tune_job
from jaxchair.studies.tune._search import (
    ResumeError,
    SearchState,
    TuneResult,
    TuneSettings,
    selection_key,
)

__all__ = [
    "CHECKPOINTS",
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_VERSION",
    "ESTIMATORS",
    "EVOSAX_METHODS",
    "HELDOUT_LABELS",
    "JOB_FILE",
    "NOISE_INDEX",
    "RISKS",
    "TUNE_VERDICTS",
    "BatchValue",
    "Blend",
    "CostProblem",
    "Estimate",
    "FirstOrder",
    "FlatParams",
    "LogGains",
    "NetworkParams",
    "ResumeError",
    "ScenarioBox",
    "SearchState",
    "ShortHorizon",
    "TuneJob",
    "TuneObjective",
    "TuneResult",
    "TuneSettings",
    "ZerothOrder",
    "batch_sampler",
    "batch_validity",
    "batch_value_and_grad",
    "canonical_job",
    "central_objects",
    "check_out_folder",
    "check_tune_memory",
    "cmaes_search",
    "cvar_risk",
    "default_optimizer",
    "estimator_text",
    "evosax_search",
    "evaluate_fn",
    "gains_from_log",
    "heldout_fraction",
    "job_difference",
    "job_fingerprint",
    "log_gains",
    "mean_risk",
    "parse_estimator",
    "parse_risk",
    "peak_torque_cost",
    "realism_table",
    "report_markdown",
    "run_tune_job",
    "running_cost",
    "sample_box",
    "scenario_cost",
    "scenarios_from_inputs",
    "selection_key",
    "softmax_risk",
    "tracking_cost",
    "tune",
    "tune_inventory",
    "tune_rules",
    "within_limits",
    "window_scenario",
    "within_torque_limits",
]
