"""The `jaxchair tune` job: gradient refinement, the gradient-free baseline on the same
budget, held-out grid sweeps of the paper's, the tuned and the baseline gains, pictures and
files. Everything it finds is written as it is found: the best gains so far and the
history are rewritten after every validation, so an interrupted job keeps its work.
"""

from __future__ import annotations

import dataclasses
import json
import math
import resource
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

from jaxchair._validate import boolean, check_memory, integer, number, numbers, sequence, string
from jaxchair.control import DEFAULT_MODEL, get_controller, smooth_sign
from jaxchair.io._files import gains_to_dict, save_gains, to_jsonable, write_json
from jaxchair.io._store import (
    FolderError,
    FolderLock,
    check_folder,
    clean,
    damaged,
    probe_lock,
    read_json_file,
    tune_inventory,
)
from jaxchair.physics._registry import get_model
from jaxchair.sim._config import SimConfig
from jaxchair.sim._realism import Realism, check_push_timing, realism_objects
from jaxchair.studies.tune import (
    RISKS,
    ScenarioBox,
    TuneObjective,
    TuneSettings,
    cmaes_search,
    default_optimizer,
    tune,
)

JOB_FILE = "job.json"


def parse_risk(text: str) -> Callable[[Any], Any]:
    """`mean`, `cvar[:ALPHA]` or `softmax[:TEMPERATURE]` -> the risk measure."""
    name, _, arg = text.partition(":")
    if name not in RISKS:
        raise ValueError(f"risk: unknown {name!r}; choose mean, cvar[:ALPHA] or softmax[:T]")
    if name == "mean":
        if arg:
            raise ValueError(f"risk: 'mean' takes no argument, got {text!r}")
        return RISKS[name]()
    if not arg:
        return RISKS[name]()
    try:
        value = number("risk", float(arg))
    except ValueError:
        raise ValueError(f"risk: {name} needs a finite number after ':', got {text!r}") from None
    return RISKS[name](value)


@dataclasses.dataclass(frozen=True)
class TuneJob:
    """Everything a `jaxchair tune` run does, as data (written to `job.json`).

    Arguments:
    - `controller`: registry name; it drives its default model.
    - `box`, `objective`, `settings`: see `ScenarioBox`, `TuneObjective`, `TuneSettings`.
    - `risk`: `mean`, `cvar:ALPHA` or `softmax:T`.
    - `learning_rate`, `clip_norm`: Adam's peak rate (cosine-decayed) and gradient clipping.
    - `gains`: starting gains (default the paper's); `names`: those tuned (default all).
    - `smooth_sign_width`: the width of `smooth_sign` that trains a controller with a
      `switching` option (HSMC); evaluation always uses the exact law.
    - `config`: how validation runs and the held-out sweeps are integrated and judged
      (`SimConfig`: horizon, step, control period, measurement delay); its `theta_p_max`
      is the objective's. `train_T`: the training horizon (default `config.T`).
    - `baseline`: `"cmaes"` (same budget of simulated scenario-steps) or `"none"`.
    - `popsize`: CMA-ES candidates per generation (default pycma's).
    - `baseline_batch`: scenarios each CMA-ES candidate is judged on per generation.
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
    gains: dict[str, float] | None = None
    names: tuple[str, ...] | None = None
    smooth_sign_width: float = 0.01
    config: SimConfig = SimConfig()
    train_T: float | None = None
    baseline: str = "cmaes"
    popsize: int | None = None
    baseline_batch: int = 8
    motor_reaction: bool = False
    heldout: tuple[int, int] = (121, 71)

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
        string("TuneJob.baseline", self.baseline, ("cmaes", "none"))
        if self.gains is not None:
            put("gains", numbers("TuneJob.gains", self.gains))
            controller.make_gains(**self.gains)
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
            lows = {k: ranges[k][0] if k in ranges else v for k, v in self.box.realism.items()}
            check_push_timing({**lows, "push_force": 1.0}, self.config.dt)
        heldout = sequence("TuneJob.heldout", self.heldout)
        if len(heldout) != 2:
            raise ValueError(f"TuneJob.heldout: expected two counts, got {self.heldout!r}")
        put("heldout", tuple(integer("TuneJob.heldout", n) for n in heldout))
        start = gains_to_dict(controller.make_gains(**(self.gains or {})))
        flat = [n for n in self.names or controller.gain_names if not start[n] > 0]
        if flat:  # gains are tuned in log space
            raise ValueError(
                f"tune: cannot tune gain(s) {flat} of {self.controller!r} from a value <= 0 "
                "(gains are tuned in log space); start from positive values or leave them "
                "out of --tune"
            )
        if self.baseline == "cmaes":  # CMA-ES gets the gradient run's budget: one generation
            n_gains = len(self.names or controller.gain_names)
            popsize = self.popsize or 4 + int(3 * math.log(n_gains))  # pycma's default
            need, have = popsize * self.baseline_batch, self.settings.steps * self.settings.batch
            if have < need:
                raise ValueError(
                    f"tune: the CMA-ES baseline needs {popsize} x {self.baseline_batch} = {need} "
                    f"runs for one generation, but steps x batch gives {have}; raise --steps or "
                    "--batch, lower --baseline-batch or --popsize, or use --baseline none"
                )
        # One pendulum range: the objective's judges the runs the config integrates.
        put("config", dataclasses.replace(self.config, theta_p_max=self.objective.theta_p_max))
        self.train_config  # noqa: B018 - validates train_T against the config's step

    @property
    def train_config(self) -> SimConfig:
        """The training runs' config: `config` with the horizon `train_T`."""
        if self.train_T is None:
            return self.config
        return dataclasses.replace(self.config, T=self.train_T)

    def to_dict(self) -> dict[str, Any]:
        return to_jsonable(dataclasses.asdict(self))


def check_tune_memory(job: TuneJob) -> None:
    """Refuse, before computing, a job whose training or held-out maps would not fit.

    Training keeps about 2 sqrt(N) checkpointed carries (~0.5 KiB each) per scenario of a
    batch (`jax.checkpoint` segments of ~sqrt(N) steps); the held-out maps are sweeps.
    """
    from jaxchair.studies.engine import check_sweep_memory, default_chunk_size

    n_steps = job.train_config.n_steps
    batch = max(job.settings.batch, job.settings.validation, job.baseline_batch)
    check_memory(
        f"training on batches of {batch} scenarios of {n_steps} steps",
        batch * (2 * math.isqrt(n_steps) + 2) * 512,
    )
    if job.heldout != (0, 0):
        spec = _heldout_spec(job, get_controller(job.controller).default_gains)
        check_sweep_memory(spec, default_chunk_size(spec, 1))


def _heldout_spec(job: TuneJob, gains: Any) -> Any:
    from jaxchair.studies.spec import GridAxis, SweepSpec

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
        realism=Realism(**job.box.central_realism, motor_reaction=job.motor_reaction),
    )


def heldout_fraction(ds: Any, objective: TuneObjective) -> dict[str, float]:
    """Balanced fractions of a held-out sweep: per SPEC, and within the motor limits."""
    import numpy as np

    balanced = np.asarray(ds["balanced"]).astype(bool)
    within = balanced & (np.asarray(ds["peak_abs_tau_w"]) <= objective.tau_w_max)
    within &= ~(np.asarray(ds["peak_abs_tau_p"]) > objective.tau_p_max)
    return {
        "balanced_within_limits": float(within.mean()),
        "balanced": float(balanced.mean()),
        "fell": float(np.asarray(ds["fell"]).mean()),
        "n": int(balanced.size),
    }


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _job_hint(out: Path) -> str:
    return f"pass --overwrite to replace the run in {str(out)!r} or choose another folder"


def check_out_folder(out: Path, job: TuneJob, overwrite: bool) -> None:
    """Refuse, before any compute, a folder `run_tune_job` would refuse: not a folder, in
    use by another run, holding entries a tuning run does not write, or (unless
    `overwrite`) holding a tuning run already."""
    out = Path(out)
    if out.is_dir():
        probe_lock(out)
    _check_folder(out, overwrite)


def _check_folder(out: Path, overwrite: bool) -> None:
    contents = check_folder(out, tune_inventory())
    if contents is None or overwrite:
        return
    previous = out / JOB_FILE
    if previous.exists():
        # Read like input: a damaged or hostile job.json is one line, never a traceback.
        doc = read_json_file(previous, _job_hint(out))
        known = {f.name for f in dataclasses.fields(TuneJob)}
        if not isinstance(doc, dict) or not set(doc) <= known:
            raise damaged(previous, "not a tuning job", _job_hint(out))
        if not isinstance(doc.get("controller"), str):
            raise damaged(previous, "no controller name", _job_hint(out))
        raise FolderError(
            f"--out {str(out)!r} already holds a tuning run of {doc['controller']} "
            f"({JOB_FILE}); {_job_hint(out)}"
        )
    if contents.results:
        first = contents.results[0].relative_to(out)
        raise FolderError(
            f"--out {str(out)!r} holds files of a tuning run ({str(first)!r}) but no "
            f"{JOB_FILE}; {_job_hint(out)}"
        )


def run_tune_job(
    job: TuneJob,
    out: str | Path,
    *,
    overwrite: bool = False,
    progress: bool = True,
    log: Callable[[str], None] = lambda msg: None,
) -> dict[str, Any]:
    """Run `job`, writing into `out`; returns the summary (also `out/summary.json`).

    Files: `job.json`; `gains.json` (the tuned gains, SPEC's gains-file format, readable by
    `--gains`) and `history.json`; `baseline_gains.json` and `baseline_history.json`;
    `heldout/{paper,tuned,baseline}/sweep.nc`; `heldout_maps.png`, `objective.png`;
    `summary.json` and `report.md`. The run holds `out`'s lock throughout; `overwrite`
    deletes only those files (`jaxchair.io._store.tune_inventory`).
    """
    out = Path(out)
    _check_folder(out, overwrite)  # before creating the folder
    with FolderLock(out, "jaxchair tune"):
        _check_folder(out, overwrite)
        # The previous run's files (with `overwrite`), or a killed run's temporary files.
        clean(out, tune_inventory(), results=overwrite)
        return _run_tune_job(job, out, progress=progress, log=log)


class _Run(NamedTuple):
    """What every stage of a tuning run shares."""

    job: TuneJob
    out: Path
    model: Any
    controller: Any
    start_gains: Any
    common: dict[str, Any]
    log: Callable[[str], None]


def _run_tune_job(
    job: TuneJob, out: Path, *, progress: bool, log: Callable[[str], None]
) -> dict[str, Any]:
    write_json(out / JOB_FILE, job.to_dict())
    run = _prepare(job, out, progress, log)
    result, methods, histories = _gradient(run)
    if job.baseline == "cmaes":
        methods["baseline"], histories["CMA-ES"] = _baseline(run, result.scenario_steps)
    if all(job.heldout):
        _heldout(run, methods, progress)
    from jaxchair.plotting import plot_tuning_history

    plot_tuning_history(histories, out / "objective.png")
    summary = {
        "controller": job.controller,
        "methods": methods,
        "check": _check_scenario(job, result.gains),
        "peak_rss_mb": _peak_rss_mb(),
        "job": job.to_dict(),
    }
    write_json(out / "summary.json", summary)
    (out / "report.md").write_text(report_markdown(summary), encoding="utf-8")
    return summary


def _prepare(job: TuneJob, out: Path, progress: bool, log: Callable[[str], None]) -> _Run:
    """The model, the controller, the paper's gains and the arguments both searches take."""
    import jax.numpy as jnp

    controller = get_controller(job.controller)
    common = dict(
        box=job.box,
        objective=job.objective,
        risk=parse_risk(job.risk),
        settings=job.settings,
        gains=controller.make_gains(**(job.gains or {})),
        names=job.names,
        config=job.config,
        dtype=jnp.float64,
        progress=progress,
    )
    model = get_model(DEFAULT_MODEL[job.controller], motor_reaction=job.motor_reaction)
    return _Run(job, out, model, controller, common["gains"], common, log)


def _saver(run: _Run, prefix: str) -> Callable[[dict, dict | None], None]:
    """`on_record` of a search: its history and best gains so far, on disk at each
    validation (an interrupted run keeps them)."""
    history: list[dict] = []

    def on_record(record: dict, best: dict | None) -> None:
        history.append(record)
        if "val_objective" in record or record is history[0]:
            write_json(run.out / f"{prefix}history.json", history)
            if best is not None:
                gains = run.controller.make_gains(**best["gains"])
                save_gains(run.out / f"{prefix}gains.json", run.controller, gains)

    return on_record


def _method(result: Any) -> dict[str, Any]:
    """A search's entry of the summary: gains, best validation, cost."""
    return {
        "gains": gains_to_dict(result.gains),
        "validation": {k: v for k, v in result.best.items() if k.startswith("val_")},
        "scenario_steps": result.scenario_steps,
        "seconds": result.seconds,
        "best_step": result.best["step"],
    }


def _gradient(run: _Run) -> tuple[Any, dict[str, dict[str, Any]], dict[str, list]]:
    """The gradient search (Adam), on a smoothed sign where the controller switches."""
    job, controller = run.job, run.controller
    train_controller = controller
    if "switching" in controller.options:
        train_controller = get_controller(
            job.controller, switching=smooth_sign(job.smooth_sign_width)
        )
    run.log(
        f"tuning {job.controller} by gradient ({job.settings.steps} steps × {job.settings.batch} scenarios)"
    )
    result = tune(
        run.model,
        controller,
        optimizer=default_optimizer(job.learning_rate, job.settings.steps, job.clip_norm),
        train_controller=train_controller,
        train_config=job.train_config,
        on_record=_saver(run, ""),
        **run.common,
    )
    write_json(run.out / "history.json", result.history)
    save_gains(run.out / "gains.json", controller, result.gains)
    paper = {
        "gains": gains_to_dict(run.start_gains),
        "validation": {k: v for k, v in result.history[0].items() if k.startswith("val_")},
    }
    return result, {"paper": paper, "tuned": _method(result)}, {"gradient (Adam)": result.history}


def _baseline(run: _Run, budget: float) -> tuple[dict[str, Any], list]:
    """The gradient-free baseline: CMA-ES on the gradient search's budget."""
    job = run.job
    run.log(f"gradient-free baseline: CMA-ES on the same budget ({budget:.3g} scenario-steps)")
    base = cmaes_search(
        run.model,
        run.controller,
        budget=budget,
        popsize=job.popsize,
        per_candidate=job.baseline_batch,
        on_record=_saver(run, "baseline_"),
        train_config=job.train_config,
        **run.common,
    )
    write_json(run.out / "baseline_history.json", base.history)
    save_gains(run.out / "baseline_gains.json", run.controller, base.gains)
    return _method(base), base.history


def _heldout(run: _Run, methods: dict[str, dict[str, Any]], progress: bool) -> None:
    """Each method's gains on the held-out grid: its fraction within limits, and the maps."""
    from jaxchair.plotting import plot_tuning_maps
    from jaxchair.studies.sweep import run_sweep

    job, datasets = run.job, {}
    for label, entry in methods.items():
        run.log(f"held-out grid {job.heldout[0]}×{job.heldout[1]}: {label} gains")
        spec = _heldout_spec(job, run.controller.make_gains(**entry["gains"]))
        ds = run_sweep(spec, run.out / "heldout" / label, overwrite=True, progress=progress)
        entry["heldout"] = heldout_fraction(ds, job.objective)
        datasets[label] = ds
    plot_tuning_maps(datasets, job.objective, run.out / "heldout_maps.png")


def _check_scenario(job: TuneJob, gains: Any) -> dict[str, Any]:
    """A named scenario to check the gains file against later (`simulate --gains`)."""
    from jaxchair.studies.runner import run_scenario

    omega_lo, omega_hi = job.box.ranges()["omega_d"]
    actuators, sensing, push = realism_objects(
        job.box.central_realism, job.box.has_actuators, job.box.has_noise, 0, push=job.box.has_push
    )
    inputs = {"theta_b0": 0.1, "omega_d": 0.5 * (omega_lo + omega_hi), "delta_m_b": 20.0}
    check = run_scenario(
        DEFAULT_MODEL[job.controller],
        job.controller,
        **inputs,
        gains=gains,
        config=job.config,
        motor_reaction=job.motor_reaction,
        actuators=actuators,
        sensing=sensing,
        push=push,
        record=False,
    )
    return {"inputs": inputs, "metrics": check.metrics}


def report_markdown(summary: dict[str, Any]) -> str:
    """A short human-readable account of a tuning run."""
    job = summary["job"]
    obj = job["objective"]
    lines = [
        f"# Gain refinement: {summary['controller']}",
        "",
        f"Box: θ_b0 {job['box']['theta_b0']}, Δm_b {job['box']['delta_m_b']}, ω_d "
        f"{job['box']['omega_d']}; limits |τ_w| ≤ {obj['tau_w_max']} N·m, |τ_p| ≤ "
        f"{obj['tau_p_max']} N·m; risk {job['risk']}; T = {job['config']['T']} s.",
        "",
        "| gains | validation objective | validation balanced within limits | held-out balanced "
        "within limits | held-out balanced (any torque) | scenario-steps | seconds |",
        "|---|---|---|---|---|---|---|",
    ]
    for label, m in summary["methods"].items():
        val = m.get("validation", {})
        held = m.get("heldout", {})
        lines.append(
            f"| {label} | {_fmt(val.get('val_objective'))} | "
            f"{_fmt(val.get('val_balanced_within_limits'))} | "
            f"{_fmt(held.get('balanced_within_limits'))} | {_fmt(held.get('balanced'))} | "
            f"{_fmt(m.get('scenario_steps'))} | {_fmt(m.get('seconds'))} |"
        )
    lines += ["", f"Peak memory (RSS): {summary['peak_rss_mb']:.0f} MB.", ""]
    for label, m in summary["methods"].items():
        lines.append(f"- {label}: `{json.dumps(m['gains'])}`")
    return "\n".join(lines) + "\n"


def _fmt(value: Any) -> str:
    if value is None:
        return "–"
    if isinstance(value, int) and not isinstance(value, bool):
        return f"{value:.3g}" if value >= 1e5 else str(value)
    return f"{value:.4g}"
