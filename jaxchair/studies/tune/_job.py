"""The `jaxchair tune` job as data: `TuneJob` (what `job.json` records), its memory check,
and the held-out grid its gains are mapped on (`heldout_fraction`).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from jaxchair._validate import boolean, check_memory, integer, number, numbers, sequence, string
from jaxchair.control import get_controller, is_policy
from jaxchair.io import gains_to_dict, to_jsonable
from jaxchair.sim import SimConfig, check_push_timing
from jaxchair.studies.engine import check_sweep_memory, default_chunk_size
from jaxchair.studies.spec import GridAxis, SweepSpec
from jaxchair.studies.tune._box import ScenarioBox
from jaxchair.studies.tune._estimators import Blend, estimator_text, parse_estimator
from jaxchair.studies.tune._evosax import EVOSAX_METHODS
from jaxchair.studies.tune._objective import TuneObjective
from jaxchair.studies.tune._params import LogGains, NetworkParams
from jaxchair.studies.tune._risk import parse_risk
from jaxchair.studies.tune._search import TuneSettings

BASELINE_NAMES = {"cmaes": "CMA-ES", "openes": "OpenAI-ES", "snes": "SNES", "pgpe": "PGPE"}
"""How a message names each gradient-free baseline (`--baseline`)."""


@dataclasses.dataclass(frozen=True)
class TuneJob:
    """Everything a `jaxchair tune` run does, as data (written to `job.json`).

    Arguments:
    - `controller`: registry name; it drives its default model.
    - `box`, `objective`, `settings`: see `ScenarioBox`, `TuneObjective`, `TuneSettings`.
    - `risk`: `mean`, `cvar:ALPHA` or `softmax:T`.
    - `learning_rate`, `clip_norm`: Adam's peak rate (cosine-decayed) and gradient clipping.
    - `gains`: starting gains (default the paper's) as `gains_to_dict` gives them (a
      policy's with its `network` table); `names`: those tuned (default all).
    - A policy controller (`policy_cm`, `policy_pm`) trains its network alone
      (`NetworkParams`: `parameterization`), its base LQI weights fixed at `gains`'
      (tune the LQI for those); it takes no `names`.
    - `smooth_sign_width`: the width of `smooth_sign` that trains a controller with a
      `switching` option (HSMC); evaluation always uses the exact law.
    - `config`: how validation runs and the held-out sweeps are integrated and judged
      (`SimConfig`: horizon, step, control period, measurement delay); its `theta_p_max`
      is the objective's. `train_T`: the training horizon (default `config.T`).
    - `baseline`: the gradient-free search on the same budget of simulated scenario-steps:
      `"cmaes"` (pycma), `"openes"`, `"snes"`, `"pgpe"` (evosax) or `"none"`.
    - `popsize`: the baseline's candidates per generation (default 4 + 3 ln n; even for
      evosax's).
    - `baseline_batch`: scenarios each baseline candidate is judged on per generation.
    - `estimator`: the gradient search's estimator as `parse_estimator` reads it
      (`first-order`, the default; `zeroth-order:sigma=0.05,samples=4`, ...), stored in
      its canonical form.
    - `motor_reaction`: the plant option of SPEC (the per-scenario realism magnitudes live
      in `box.realism`); with `config`'s timing it holds in training, validation and the
      held-out maps alike.
    - `heldout`: `(n_theta_b0, n_delta_m_b)` of the held-out grid over the box's θ_b0 and
      Δm_b ranges at the box's ω_d (its midpoint if a range); `(0, 0)` skips it.
    """

    controller: str = "qsmc"
    box: ScenarioBox = ScenarioBox()
    objective: TuneObjective = TuneObjective()
    settings: TuneSettings = TuneSettings()
    risk: str = "mean"
    learning_rate: float = 0.05
    clip_norm: float = 1.0
    gains: dict[str, Any] | None = None
    names: tuple[str, ...] | None = None
    smooth_sign_width: float = 0.01
    config: SimConfig = SimConfig()
    train_T: float | None = None
    baseline: str = "cmaes"
    popsize: int | None = None
    baseline_batch: int = 8
    motor_reaction: bool = False
    heldout: tuple[int, int] = (121, 71)
    estimator: str = "first-order"

    def __post_init__(self) -> None:
        def put(name: str, value: Any) -> None:
            object.__setattr__(self, name, value)

        controller = get_controller(string("TuneJob.controller", self.controller))
        for name, kind in (
            ("box", ScenarioBox),
            ("objective", TuneObjective),
            ("settings", TuneSettings),
            ("config", SimConfig),
        ):
            if not isinstance(getattr(self, name), kind):
                raise ValueError(f"TuneJob.{name}: expected a {kind.__name__}")
        parse_risk(string("TuneJob.risk", self.risk))
        string("TuneJob.baseline", self.baseline, ("cmaes", *EVOSAX_METHODS, "none"))
        estimator = parse_estimator(string("TuneJob.estimator", self.estimator))
        put("estimator", estimator_text(estimator))
        policy = is_policy(controller)
        if self.gains is not None:
            if not isinstance(self.gains, dict):
                raise ValueError(
                    f"TuneJob.gains: expected a table, got {type(self.gains).__name__}"
                )
            network = self.gains.get("network") if policy else None
            scalars = {k: v for k, v in self.gains.items() if not (policy and k == "network")}
            checked = numbers("TuneJob.gains", scalars)
            start_gains = controller.make_gains(
                **checked, **({} if network is None else {"network": network})
            )
            # A policy's network as the table of lists a gains dict holds (checked).
            put("gains", checked if network is None else gains_to_dict(start_gains))
        if self.names is not None and policy:
            raise ValueError(
                f"tune: {self.controller!r} trains its network (its LQI weights stay fixed), "
                f"so it takes no --tune; tune {controller.options['base']!r} for the weights "
                "and start from its gains file (--gains)"
            )
        if self.names is not None:
            names = tuple(string("TuneJob.names", n) for n in sequence("TuneJob.names", self.names))
            unknown = sorted(set(names) - set(controller.gain_names))
            if unknown or not names:
                raise ValueError(
                    f"tune: unknown gain(s) {unknown} for {self.controller!r}; "
                    f"known: {list(controller.gain_names)}"
                )
            put("names", names)
        for name in ("learning_rate", "clip_norm", "smooth_sign_width"):
            put(name, number(f"TuneJob.{name}", getattr(self, name), positive=True))
        if self.train_T is not None:
            put("train_T", number("TuneJob.train_T", self.train_T, positive=True))
        put("baseline_batch", integer("TuneJob.baseline_batch", self.baseline_batch, low=1))
        if self.popsize is not None:
            put("popsize", integer("TuneJob.popsize", self.popsize, low=2))
        put("motor_reaction", boolean("TuneJob.motor_reaction", self.motor_reaction))
        if self.box.has_push:  # the shortest pulse the box can draw must last a step
            ranges = self.box.ranges()
            lows = {**self.box.fixed_realism, **{k: ranges[k][0] for k in self.box.realism_ranges}}
            check_push_timing({**lows, "push_force": 1.0}, self.config.dt)
        heldout = sequence("TuneJob.heldout", self.heldout)
        if len(heldout) != 2:
            raise ValueError(f"TuneJob.heldout: expected two counts, got {self.heldout!r}")
        put("heldout", tuple(integer("TuneJob.heldout", n) for n in heldout))
        start_gains = controller.make_gains(**(self.gains or {}))
        start = gains_to_dict(start_gains)
        tuned = () if policy else self.names or controller.gain_names
        flat = [n for n in tuned if not start[n] > 0]
        if flat:  # gains are tuned in log space
            raise ValueError(
                f"tune: cannot tune gain(s) {flat} of {self.controller!r} from a value <= 0 "
                "(gains are tuned in log space); start from positive values or leave them "
                "out of --tune"
            )
        if self.baseline != "none":  # the baseline gets the gradient run's budget: one generation
            n_gains = len(tuned)
            if policy:  # the network's weights, whatever its widths
                n_gains = int(NetworkParams().init(controller, start_gains).size)
            popsize = self.popsize or 4 + int(3 * math.log(n_gains))  # pycma's default
            popsize += popsize % 2 if self.baseline in EVOSAX_METHODS else 0
            need, have = popsize * self.baseline_batch, self.settings.steps * self.settings.batch
            if have < need:
                method = BASELINE_NAMES.get(self.baseline, self.baseline)
                raise ValueError(
                    f"tune: the {method} baseline needs {popsize} x {self.baseline_batch} = {need} "
                    f"runs for one generation, but steps x batch gives {have}; raise --steps or "
                    "--batch, lower --baseline-batch or --popsize, or use --baseline none"
                )
        # One pendulum range: the objective's judges the runs the config integrates.
        put("config", dataclasses.replace(self.config, theta_p_max=self.objective.theta_p_max))
        # Validates train_T against the config's step, and a window against the horizon.
        parse_estimator(self.estimator).scenario_steps(1, self.train_config)

    @property
    def parameterization(self) -> LogGains | NetworkParams:
        """What the searches move: `NetworkParams()` for a policy controller, else
        `LogGains(names)`."""
        controller = get_controller(self.controller)
        if is_policy(controller):
            return NetworkParams()
        return LogGains(self.names).resolve(controller)

    @property
    def train_config(self) -> SimConfig:
        """The training runs' config: `config` with the horizon `train_T`."""
        if self.train_T is None:
            return self.config
        return dataclasses.replace(self.config, T=self.train_T)

    def to_dict(self) -> dict[str, Any]:
        """The job as `job.json` records it (the box's realism as its table of names)."""
        doc = dataclasses.asdict(self)
        doc["box"] = self.box.to_dict()
        return to_jsonable(doc)


def check_tune_memory(job: TuneJob) -> None:
    """Refuse, before computing, a job whose training or held-out maps would not fit.

    Training keeps about 2 sqrt(N) checkpointed carries (~0.5 KiB each) per scenario of a
    batch (`jax.checkpoint` segments of ~sqrt(N) steps); the held-out maps are sweeps.
    """
    n_steps = job.train_config.n_steps
    estimator = parse_estimator(job.estimator)
    # Blend backpropagates `samples` perturbed runs per scenario at once.
    per_scenario = estimator.samples if isinstance(estimator, Blend) else 1
    batch = max(job.settings.batch * per_scenario, job.settings.validation, job.baseline_batch)
    check_memory(
        f"training on batches of {batch} scenarios of {n_steps} steps",
        batch * (2 * math.isqrt(n_steps) + 2) * 512,
    )
    if job.heldout != (0, 0):
        spec = _heldout_spec(job, get_controller(job.controller).default_gains)
        check_sweep_memory(spec, default_chunk_size(spec, 1))


def _heldout_spec(job: TuneJob, gains: Any) -> SweepSpec:
    """The held-out grid of `gains` over the box's θ_b0 × Δm_b at its centre otherwise."""
    ranges = job.box.ranges()
    n_theta, n_mass = job.heldout
    fixed = {"omega_d": 0.5 * sum(ranges["omega_d"])}
    fixed.update({k: 0.5 * (lo + hi) for k, (lo, hi) in ranges.items() if k in job.box.params})
    return SweepSpec(
        controllers=(job.controller,),
        grid=(
            GridAxis("theta_b0", *ranges["theta_b0"], n_theta),
            GridAxis("delta_m_b", *ranges["delta_m_b"], n_mass),
        ),
        fixed=fixed,
        gains={job.controller: gains_to_dict(gains)},
        config=job.config,
        realism=dataclasses.replace(job.box.realism, motor_reaction=job.motor_reaction),
    )


def heldout_fraction(ds: Any, objective: TuneObjective) -> dict[str, float]:
    """Balanced and tracking fractions of a held-out sweep: per SPEC, and within the
    objective's motor limits (both verdicts, whatever the tuning targeted)."""
    balanced = np.asarray(ds["balanced"]).astype(bool)
    tracking = np.asarray(ds["tracking"]).astype(bool)
    torque_ok = np.asarray(ds["peak_abs_tau_w"]) <= objective.tau_w_max
    torque_ok &= ~(np.asarray(ds["peak_abs_tau_p"]) > objective.tau_p_max)
    return {
        "balanced_within_limits": float((balanced & torque_ok).mean()),
        "tracking_within_limits": float((tracking & torque_ok).mean()),
        "balanced": float(balanced.mean()),
        "tracking": float(tracking.mean()),
        "fell": float(np.asarray(ds["fell"]).mean()),
        "n": int(balanced.size),
    }
