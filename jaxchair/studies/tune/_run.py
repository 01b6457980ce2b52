"""Running a `jaxchair tune` job: the gradient search, the gradient-free baseline on its
budget, held-out grid sweeps of the paper's, the tuned and the baseline gains, pictures and
files. Everything it finds is written as it is found: the best gains so far and the
history are rewritten after every validation, and each search's state after every
iteration (`checkpoint.npz`, `baseline_checkpoint.npz`), so an interrupted job keeps its
work and `resume` finishes it with the result of an uninterrupted one.
"""

from __future__ import annotations

import json
import resource
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax.numpy as jnp

from jaxchair.control import DEFAULT_MODEL, get_controller, smooth_sign
from jaxchair.io import (
    FolderError,
    atomic_write_text,
    fingerprint,
    gains_record,
    save_gains,
    warn,
    write_json,
)
from jaxchair.physics import get_model
from jaxchair.studies import _durable
from jaxchair.studies.runner import run_scenario
from jaxchair.studies.sweep import prepare_folder_check, run_sweep
from jaxchair.studies.tune._box import central_objects
from jaxchair.studies.tune._cmaes import cmaes_search
from jaxchair.studies.tune._estimators import parse_estimator
from jaxchair.studies.tune._evosax import evosax_search
from jaxchair.studies.tune._folder import (
    CHECKPOINTS,
    _load_checkpoint,
    _Run,
    _save_checkpoint,
    tune_rules,
)
from jaxchair.studies.tune._gains import default_optimizer
from jaxchair.studies.tune._gradient import tune
from jaxchair.studies.tune._job import TuneJob, _heldout_spec, heldout_fraction
from jaxchair.studies.tune._params import NetworkParams
from jaxchair.studies.tune._risk import parse_risk
from jaxchair.studies.tune._search import ResumeError, SearchState


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run_tune_job(
    job: TuneJob,
    out: str | Path,
    *,
    overwrite: bool = False,
    resume: bool = False,
    progress: bool = True,
    log: Callable[[str], None] = lambda msg: None,
) -> dict[str, Any]:
    """Run `job`, writing into `out`; returns the summary (also `out/summary.json`).

    Files: `job.json`; `gains.json` (the tuned gains, SPEC's gains-file format, readable by
    `--gains`; for a policy controller a policy file, its network trained) and
    `history.json`; `baseline_gains.json` and `baseline_history.json`;
    `checkpoint.npz` and `baseline_checkpoint.npz` (each search's state after every
    iteration); `heldout/{paper,tuned,baseline}/sweep.nc`; `heldout_maps.png`,
    `objective.png`; `summary.json` and `report.md`. The run holds `out`'s lock
    throughout; `overwrite` deletes only those files (`tune_inventory`): the durable-run
    layer's rules (`tune_rules`), with `job.json` as the run file.

    `resume`: finish the run `out` holds, which must be of the same job (else
    `FolderError` naming the first field that differs): each search goes on from its
    checkpoint (one that is damaged or not this job's is recomputed, with a warning), the
    held-out sweeps from their chunks. The gains, histories (but their `seconds`) and
    held-out numbers are those of an uninterrupted run, bit for bit, when the run resumes
    on as many devices (`--host-devices`) as it started on.
    """
    out = Path(out)
    if resume and overwrite:
        raise FolderError("resume and overwrite exclude each other")
    # The layer checks the folder before creating it, then again under its lock; it deletes
    # the previous run's files (with `overwrite`) or a killed run's temporary files, and
    # writes job.json for a fresh run. It gives the job document the run keeps: the stored
    # one when resuming (which `canonical_job` matched to `job`), else `job`'s.
    with _durable.open_run(
        out, tune_rules(), job, job.to_dict(), resume=resume, overwrite=overwrite
    ) as kept:
        return _run_tune_job(job, out, fingerprint(kept), resume, progress, log)


def _run_tune_job(
    job: TuneJob,
    out: Path,
    identity: str,
    resume: bool,
    progress: bool,
    log: Callable[[str], None],
) -> dict[str, Any]:
    run = _prepare(job, out, progress, log, resume, identity)
    result, methods, histories = _gradient(run)
    found = {"paper": run.start_gains, "tuned": result.gains}
    if job.baseline != "none":
        label = _BASELINE_LABELS[job.baseline]
        base = _baseline(run, result.scenario_steps)
        methods["baseline"], histories[label], found["baseline"] = (
            _method(base),
            base.history,
            base.gains,
        )
    if all(job.heldout):
        _heldout(run, methods, found, progress)
    from jaxchair.plotting import plot_tuning_history  # here: plotting loads pyplot

    plot_tuning_history(histories, out / "objective.png")
    summary = {
        "controller": job.controller,
        "verdict": job.objective.verdict,
        "methods": methods,
        "check": _check_scenario(job, result.gains),
        "peak_rss_mb": _peak_rss_mb(),
        "job": job.to_dict(),
    }
    write_json(out / "summary.json", summary)
    atomic_write_text(out / "report.md", report_markdown(summary))
    return summary


def _prepare(
    job: TuneJob,
    out: Path,
    progress: bool,
    log: Callable[[str], None],
    resume: bool,
    identity: str,
) -> _Run:
    """The model, the controller, the paper's gains and the arguments both searches take;
    `identity`, the job fingerprint the checkpoints carry."""
    controller = get_controller(job.controller)
    common = dict(
        box=job.box,
        objective=job.objective,
        risk=parse_risk(job.risk),
        settings=job.settings,
        gains=controller.make_gains(**(job.gains or {})),
        parameterization=job.parameterization,
        config=job.config,
        dtype=jnp.float64,
        progress=progress,
    )
    model = get_model(DEFAULT_MODEL[job.controller], motor_reaction=job.motor_reaction)
    return _Run(job, out, model, controller, common["gains"], common, log, resume, identity)


def _saver(
    run: _Run, prefix: str, resumed: SearchState | None
) -> Callable[[dict, dict | None], None]:
    """`on_record` of a search: its history and best gains so far, on disk at each
    validation (an interrupted run keeps them)."""
    history: list[dict] = [] if resumed is None else list(resumed.history)

    def on_record(record: dict, best: dict | None) -> None:
        history.append(record)
        if "val_objective" in record or record is history[0]:
            write_json(run.out / f"{prefix}history.json", history)
            if best is not None:
                param = run.common["parameterization"]
                gains = param.from_record(run.controller, run.start_gains, best["gains"])
                save_gains(run.out / f"{prefix}gains.json", run.controller, gains)

    return on_record


def _method(result: Any) -> dict[str, Any]:
    """A search's entry of the summary: gains (a policy's network by its checksum: the
    weights are in the gains file), best validation, cost."""
    return {
        "gains": gains_record(result.gains),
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
    result = _resumable(
        run,
        "",
        lambda **more: tune(
            run.model,
            controller,
            optimizer=default_optimizer(job.learning_rate, job.settings.steps, job.clip_norm),
            train_controller=train_controller,
            train_config=job.train_config,
            estimator=parse_estimator(job.estimator),
            **more,
            **run.common,
        ),
    )
    write_json(run.out / "history.json", result.history)
    save_gains(run.out / "gains.json", controller, result.gains)
    paper = {
        "gains": gains_record(run.start_gains),
        "validation": {k: v for k, v in result.history[0].items() if k.startswith("val_")},
    }
    label = "gradient (Adam)" if job.estimator == "first-order" else f"Adam, {job.estimator}"
    return result, {"paper": paper, "tuned": _method(result)}, {label: result.history}


def _resumable(run: _Run, prefix: str, search: Callable[..., Any]) -> Any:
    """Run `search` saving its history and checkpoint as it goes, from the checkpoint a
    resumed run left (a state the search cannot take is a warning, and it starts again)."""
    state = _load_checkpoint(run, prefix)
    if state is not None:
        name = "baseline" if prefix else "gradient"
        run.log(f"resuming the {name} search after {len(state.history)} of its records")
        try:
            return search(
                on_record=_saver(run, prefix, state),
                on_checkpoint=_save_checkpoint(run, prefix),
                resume=state,
            )
        except ResumeError as exc:
            warn(
                f"checkpoint {str(run.out / CHECKPOINTS[prefix])!r}: {exc}; that search starts again"
            )
    return search(on_record=_saver(run, prefix, None), on_checkpoint=_save_checkpoint(run, prefix))


def _baseline(run: _Run, budget: float) -> Any:
    """The gradient-free baseline (CMA-ES or an evosax strategy) on the gradient search's
    budget: its `TuneResult`."""
    job = run.job
    label = _BASELINE_LABELS[job.baseline]
    run.log(f"gradient-free baseline: {label} on the same budget ({budget:.3g} scenario-steps)")
    search, more_args = cmaes_search, {}
    if job.baseline != "cmaes":
        search = evosax_search
        more_args = {"method": job.baseline, "learning_rate": job.learning_rate}
    if isinstance(run.common["parameterization"], NetworkParams):
        more_args["sigma0"] = NETWORK_SIGMA0
    base = _resumable(
        run,
        "baseline_",
        lambda **more: search(
            run.model,
            run.controller,
            budget=budget,
            popsize=job.popsize,
            per_candidate=job.baseline_batch,
            train_config=job.train_config,
            **more_args,
            **more,
            **run.common,
        ),
    )
    write_json(run.out / "baseline_history.json", base.history)
    save_gains(run.out / "baseline_gains.json", run.controller, base.gains)
    return base


NETWORK_SIGMA0 = 0.02
"""The baselines' initial deviation on a policy's network weights: each of the ~10³ weights
moves by ~0.02, a residual torque of a few N·m (the log-gains' 0.5 would saturate it)."""
_BASELINE_LABELS = {"cmaes": "CMA-ES", "openes": "OpenAI-ES", "snes": "SNES", "pgpe": "PGPE"}


def _heldout(
    run: _Run, methods: dict[str, dict[str, Any]], found: dict[str, Any], progress: bool
) -> None:
    """Each method's gains (`found`, by label) on the held-out grid: its fraction within
    limits, and the maps."""
    from jaxchair.plotting import plot_tuning_maps  # here: plotting loads pyplot

    job, datasets = run.job, {}
    for label, entry in methods.items():
        run.log(f"held-out grid {job.heldout[0]}×{job.heldout[1]}: {label} gains")
        spec = _heldout_spec(job, found[label])
        folder = run.out / "heldout" / label
        resume = run.resume and (folder / "run.json").exists()
        if resume:  # a resumed run finishes (or reuses) its own sweep, and replaces any other
            try:
                prepare_folder_check(folder, spec, resume=True, overwrite=False)
            except FolderError:
                resume = False
        ds = run_sweep(spec, folder, resume=resume, overwrite=not resume, progress=progress)
        entry["heldout"] = heldout_fraction(ds, job.objective)
        datasets[label] = ds
    plot_tuning_maps(datasets, job.objective, run.out / "heldout_maps.png")


def _check_scenario(job: TuneJob, gains: Any) -> dict[str, Any]:
    """A named scenario to check the gains file against later (`simulate --gains`)."""
    omega_lo, omega_hi = job.box.ranges()["omega_d"]
    actuators, sensing, push = central_objects(job.box)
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
    verdict = obj.get("verdict", "balanced")  # written before the choice: balanced
    lines = [
        f"# Gain refinement: {summary['controller']}",
        "",
        f"Box: θ_b0 {job['box']['theta_b0']}, Δm_b {job['box']['delta_m_b']}, ω_d "
        f"{job['box']['omega_d']}; limits |τ_w| ≤ {obj['tau_w_max']} N·m, |τ_p| ≤ "
        f"{obj['tau_p_max']} N·m; risk {job['risk']}; T = {job['config']['T']} s.",
        f"Target verdict: {verdict}; the gains kept are those with the best validated {verdict} "
        "within limits. Tracking: balanced, and at the end |θ̇_w − ω_d| ≤ 0.1 |ω_d| + 0.5 rad/s.",
        "",
        "| gains | validation objective | validation balanced within limits | validation "
        "tracking within limits | held-out balanced within limits | held-out tracking within "
        "limits | held-out balanced (any torque) | held-out tracking (any torque) | "
        "scenario-steps | seconds |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for label, m in summary["methods"].items():
        val = m.get("validation", {})
        held = m.get("heldout", {})
        cells = [
            val.get("val_objective"),
            val.get("val_balanced_within_limits"),
            val.get("val_tracking_within_limits"),
            held.get("balanced_within_limits"),
            held.get("tracking_within_limits"),
            held.get("balanced"),
            held.get("tracking"),
            m.get("scenario_steps"),
            m.get("seconds"),
        ]
        lines.append(f"| {label} | " + " | ".join(_fmt(c) for c in cells) + " |")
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
