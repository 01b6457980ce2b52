"""The `jaxchair tune` job: gradient refinement, the gradient-free baseline on the same
budget, held-out grid sweeps of the paper's, the tuned and the baseline gains, pictures and
files. Everything it finds is written as it is found: the best gains so far and the
history are rewritten after every validation, and each search's state after every
iteration (`checkpoint.npz`, `baseline_checkpoint.npz`), so an interrupted job keeps its
work and `resume` finishes it with the result of an uninterrupted one.
"""

from __future__ import annotations

import dataclasses
import json
import math
import resource
import struct
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

from jaxchair._validate import boolean, check_memory, integer, number, numbers, sequence, string
from jaxchair.control import DEFAULT_MODEL, get_controller, smooth_sign
from jaxchair.io._files import (
    atomic_write_text,
    gains_to_dict,
    save_gains,
    to_jsonable,
    write_json,
)
from jaxchair.io._store import (
    CHECKSUM,
    IDENTITY,
    FolderError,
    FolderLock,
    check_folder,
    checked_identity,
    clean,
    damaged,
    fingerprint,
    probe_lock,
    read_json_file,
    tune_inventory,
    warn,
    write_checked_npz,
)
from jaxchair.physics._registry import get_model
from jaxchair.plotting import plot_tuning_history, plot_tuning_maps
from jaxchair.sim._config import SimConfig
from jaxchair.sim._realism import Realism, check_push_timing, realism_objects
from jaxchair.studies.tune import (
    RISKS,
    ResumeError,
    ScenarioBox,
    SearchState,
    TuneObjective,
    TuneSettings,
    cmaes_search,
    default_optimizer,
    tune,
)

JOB_FILE = "job.json"
CHECKPOINTS = {"": "checkpoint.npz", "baseline_": "baseline_checkpoint.npz"}
"""Each search's state after its last iteration, by the prefix of its files."""
CHECKPOINT_FORMAT = "jaxchair-tune-checkpoint"
CHECKPOINT_VERSION = 1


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
    """Balanced and tracking fractions of a held-out sweep: per SPEC, and within the
    objective's motor limits (both verdicts, whatever the tuning targeted)."""
    import numpy as np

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


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _job_hint(out: Path) -> str:
    return f"pass --overwrite to replace the run in {str(out)!r} or choose another folder"


def check_out_folder(out: Path, job: TuneJob, overwrite: bool, resume: bool = False) -> None:
    """Refuse, before any compute, a folder `run_tune_job` would refuse: not a folder, in
    use by another run, holding entries a tuning run does not write, holding a tuning run
    already (unless `overwrite` or `resume`), or, with `resume`, holding none or one of
    another job (naming the first field that differs).

    Arguments:
    - `out`: the output folder.
    - `job`: the job to run (compared with the folder's `job.json` on `resume`).
    - `overwrite`, `resume`: as in `run_tune_job`; they exclude each other.
    """
    out = Path(out)
    if resume and overwrite:
        raise FolderError("resume and overwrite exclude each other")
    if out.is_dir():
        probe_lock(out)
    _check_folder(out, job, overwrite, resume)


def job_difference(stored: Any, current: Any, path: str = "") -> str | None:
    """The first field (dotted, e.g. `settings.steps`) where two `job.json` documents
    differ, with both values; None where they are equal.

    Arguments:
    - `stored`, `current`: the documents (`TuneJob.to_dict()` or a read `job.json`).
    - `path`: the dotted name of where they sit (for the recursion).
    """
    if isinstance(stored, dict) and isinstance(current, dict):
        for key in sorted(set(stored) | set(current)):
            where = f"{path}.{key}" if path else key
            if key not in stored or key not in current:
                side = "the stored job" if key not in stored else "this job"
                return f"{where} (absent from {side})"
            found = job_difference(stored[key], current[key], where)
            if found is not None:
                return found
        return None
    if stored == current and type(stored) is type(current):
        return None
    return f"{path or 'the job'} (stored {json.dumps(stored)}, now {json.dumps(current)})"


def _check_folder(out: Path, job: TuneJob, overwrite: bool, resume: bool) -> None:
    contents = check_folder(out, tune_inventory())
    if overwrite:
        return
    if contents is None:
        if resume:
            raise FolderError(f"--resume: nothing to resume in {str(out)!r} (no such folder)")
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
        if resume:
            # The same arguments or none: a resumed search must be the search that stopped.
            differs = job_difference(doc, job.to_dict())
            if differs is not None:
                raise FolderError(
                    f"--resume: the tuning run in {str(out)!r} was started with other "
                    f"arguments: {differs}; give the same arguments, or --overwrite"
                )
            return
        raise FolderError(
            f"--out {str(out)!r} already holds a tuning run of {doc['controller']} "
            f"({JOB_FILE}); pass --resume to finish it, --overwrite to replace it, or "
            "choose another folder"
        )
    if resume:
        raise FolderError(f"--resume: nothing to resume in {str(out)!r} (no {JOB_FILE})")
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
    resume: bool = False,
    progress: bool = True,
    log: Callable[[str], None] = lambda msg: None,
) -> dict[str, Any]:
    """Run `job`, writing into `out`; returns the summary (also `out/summary.json`).

    Files: `job.json`; `gains.json` (the tuned gains, SPEC's gains-file format, readable by
    `--gains`) and `history.json`; `baseline_gains.json` and `baseline_history.json`;
    `checkpoint.npz` and `baseline_checkpoint.npz` (each search's state after every
    iteration); `heldout/{paper,tuned,baseline}/sweep.nc`; `heldout_maps.png`,
    `objective.png`; `summary.json` and `report.md`. The run holds `out`'s lock
    throughout; `overwrite` deletes only those files (`jaxchair.io._store.tune_inventory`).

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
    _check_folder(out, job, overwrite, resume)  # before creating the folder
    with FolderLock(out, "jaxchair tune"):
        _check_folder(out, job, overwrite, resume)
        # The previous run's files (with `overwrite`), or a killed run's temporary files.
        clean(out, tune_inventory(), results=overwrite)
        return _run_tune_job(job, out, resume=resume, progress=progress, log=log)


class _Run(NamedTuple):
    """What every stage of a tuning run shares."""

    job: TuneJob
    out: Path
    model: Any
    controller: Any
    start_gains: Any
    common: dict[str, Any]
    log: Callable[[str], None]
    resume: bool


def _run_tune_job(
    job: TuneJob, out: Path, *, resume: bool, progress: bool, log: Callable[[str], None]
) -> dict[str, Any]:
    if not resume:  # a resumed run's job.json is this job's already (`_check_folder`)
        write_json(out / JOB_FILE, job.to_dict())
    run = _prepare(job, out, progress, log, resume)
    result, methods, histories = _gradient(run)
    if job.baseline == "cmaes":
        methods["baseline"], histories["CMA-ES"] = _baseline(run, result.scenario_steps)
    if all(job.heldout):
        _heldout(run, methods, progress)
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
    job: TuneJob, out: Path, progress: bool, log: Callable[[str], None], resume: bool
) -> _Run:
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
    return _Run(job, out, model, controller, common["gains"], common, log, resume)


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
                gains = run.controller.make_gains(**best["gains"])
                save_gains(run.out / f"{prefix}gains.json", run.controller, gains)

    return on_record


def _devices() -> int:
    import jax

    return len(jax.local_devices())


def _checkpoint_doc(run: _Run, prefix: str) -> dict[str, Any]:
    """What a checkpoint must match to be resumed from: this job, this search, as many
    devices (a batch split over another number of them sums in another order)."""
    return {
        "format": CHECKPOINT_FORMAT,
        "format_version": CHECKPOINT_VERSION,
        "job": fingerprint(run.job.to_dict()),
        "search": prefix or "gradient",
        "devices": _devices(),
    }


def _save_checkpoint(run: _Run, prefix: str) -> Callable[[SearchState], None]:
    """`on_checkpoint` of a search: its `SearchState`, whole or not at all (written under a
    temporary name and renamed), with a checksum over its identity, history and arrays."""

    def save(state: SearchState) -> None:
        import numpy as np

        # allow_nan: a history's NaN (an objective nothing finite went into) must come
        # back as NaN, not as the `null` of the strict JSON files, for the same history.
        doc = {
            **_checkpoint_doc(run, prefix),
            "history": state.history,
            "best": state.best,
            "stale": state.stale,
        }
        text = json.dumps(doc, allow_nan=True, separators=(",", ":"))
        arrays = {f"state_{k}": np.asarray(v) for k, v in state.arrays.items()}
        write_checked_npz(run.out / CHECKPOINTS[prefix], text, arrays)

    return save


class _Rejected(Exception):
    """A checkpoint that cannot be resumed from; the search starts again."""


def _load_checkpoint(run: _Run, prefix: str) -> SearchState | None:
    """The `SearchState` a resumed search goes on from: None for a fresh run or a missing
    checkpoint; a damaged checkpoint, or one of another job, is a warning and None (the
    search is recomputed); one made on another number of devices is refused."""
    path = run.out / CHECKPOINTS[prefix]
    if not run.resume or not path.exists():
        return None
    try:
        state, doc = _read_checkpoint(path)
        expected = _checkpoint_doc(run, prefix)
        for key in ("format", "format_version", "job", "search"):
            if doc.get(key) != expected[key]:
                raise _Rejected(f"its {key} is {doc.get(key)!r}, not {expected[key]!r}")
    except _Rejected as exc:
        warn(f"checkpoint {str(path)!r} {exc}; that search starts again")
        return None
    if doc.get("devices") != expected["devices"]:
        raise FolderError(
            f"--resume: {str(path)!r} was computed on {doc.get('devices')} device(s), this "
            f"run has {expected['devices']}; resume with --host-devices {doc.get('devices')} "
            "for the uninterrupted run's result"
        )
    return state


def _read_checkpoint(path: Path) -> tuple[SearchState, dict[str, Any]]:
    """A checkpoint file's state and identity; `_Rejected` if it is damaged."""
    import numpy as np

    try:
        with np.load(path, allow_pickle=False) as data:
            if not {IDENTITY, CHECKSUM} <= set(data.files):
                raise _Rejected("is damaged (no identity)")
            text, stored_sum = str(data[IDENTITY]), str(data[CHECKSUM])
            arrays = {k: data[k] for k in data.files if k.startswith("state_")}
            if set(data.files) != {IDENTITY, CHECKSUM, *arrays}:
                raise _Rejected("is damaged (it holds other arrays)")
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError, struct.error) as exc:
        raise _Rejected(f"is damaged ({type(exc).__name__})") from None
    doc = checked_identity(text, stored_sum, arrays, _Rejected)
    history, best, stale = (doc.get(k) for k in ("history", "best", "stale"))
    if not (
        isinstance(history, list)
        and all(isinstance(r, dict) for r in history)
        and (best is None or type(best) is int)
        and type(stale) is int
    ):
        raise _Rejected("is damaged (its state is not a search's)")
    state = SearchState(history, best, stale, {k[6:]: v for k, v in arrays.items()})
    return state, doc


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
    result = _resumable(
        run,
        "",
        lambda **more: tune(
            run.model,
            controller,
            optimizer=default_optimizer(job.learning_rate, job.settings.steps, job.clip_norm),
            train_controller=train_controller,
            train_config=job.train_config,
            **more,
            **run.common,
        ),
    )
    write_json(run.out / "history.json", result.history)
    save_gains(run.out / "gains.json", controller, result.gains)
    paper = {
        "gains": gains_to_dict(run.start_gains),
        "validation": {k: v for k, v in result.history[0].items() if k.startswith("val_")},
    }
    return result, {"paper": paper, "tuned": _method(result)}, {"gradient (Adam)": result.history}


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


def _baseline(run: _Run, budget: float) -> tuple[dict[str, Any], list]:
    """The gradient-free baseline: CMA-ES on the gradient search's budget."""
    job = run.job
    run.log(f"gradient-free baseline: CMA-ES on the same budget ({budget:.3g} scenario-steps)")
    base = _resumable(
        run,
        "baseline_",
        lambda **more: cmaes_search(
            run.model,
            run.controller,
            budget=budget,
            popsize=job.popsize,
            per_candidate=job.baseline_batch,
            train_config=job.train_config,
            **more,
            **run.common,
        ),
    )
    write_json(run.out / "baseline_history.json", base.history)
    save_gains(run.out / "baseline_gains.json", run.controller, base.gains)
    return _method(base), base.history


def _heldout(run: _Run, methods: dict[str, dict[str, Any]], progress: bool) -> None:
    """Each method's gains on the held-out grid: its fraction within limits, and the maps."""
    from jaxchair.studies.sweep import prepare_folder_check, run_sweep

    job, datasets = run.job, {}
    for label, entry in methods.items():
        run.log(f"held-out grid {job.heldout[0]}×{job.heldout[1]}: {label} gains")
        spec = _heldout_spec(job, run.controller.make_gains(**entry["gains"]))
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
