"""`jaxchair tune`: refine a controller's gains by gradient descent through the simulator.

A policy controller (`--controller policy_pm`, `policy_cm`) trains its network, its base
LQI weights fixed: `--gains` takes a policy file (go on from a trained policy) or the base
LQI's gains file (its weights, a fresh network); `--lr` defaults to 0.005 for a network.

The scenarios are drawn from a box (`--theta-b0 LOW:HIGH`, `--plant l=LOW:HIGH`, ...); the
realism flags hold on every scenario as in `simulate` (`--tau-w-max` clips the wheel
torque); the objective judges the runs against its own limits (`--limit-tau-w`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
from pathlib import Path
from typing import Any

from jaxchair.cli import _app, _options
from jaxchair.cli._app import UsageError
from jaxchair.cli._types import (
    Grammar,
    finite_float,
    name_value,
    nonnegative_int,
    positive_int,
)

DEFAULT_TUNE_DIR = Path("jaxchair-results") / "tune"
LIMIT_FLAGS = {"tau_w_max": "--limit-tau-w", "tau_p_max": "--limit-tau-p"}
"""The objective's judged motor limits (`TuneObjective`), by flag."""


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "tune",
        help="refine a controller's gains by gradient descent through the simulator",
        description="Refine gains by gradient descent (Adam) on a robust objective over a box "
        "of scenarios; compare with CMA-ES on the same budget; map paper, tuned and baseline "
        "gains on a held-out grid. Writes gains.json (readable by --gains), histories, "
        "maps, summary.json and report.md.",
    )
    p.add_argument(
        "--controller", default="qsmc", metavar="NAME", help="controller to tune (default qsmc)"
    )
    _options.add_scenario_options(p, Grammar.BOX)
    _options.add_plant_options(p, Grammar.BOX, nominal=False)
    _options.add_realism_options(p, Grammar.VALUE, noise_seed=False, push=Grammar.BOX)
    _options.add_config_options(p, ("T", "dt", "control_every", "delay_periods", "theta_p_max"))
    _options.add_gains_options(p, Grammar.VALUE)
    _add_objective_options(p)
    _add_optimiser_options(p)
    p.add_argument(
        "--heldout",
        default="121x71",
        metavar="NxM|none",
        help="held-out grid over θ_b0 × Δm_b (default 121x71)",
    )
    _options.add_folder_options(p, DEFAULT_TUNE_DIR, resume=True)
    p.set_defaults(run=run)


def _add_objective_options(p: argparse.ArgumentParser) -> None:
    from jaxchair.studies.tune import TuneObjective

    defaults = {f.name: f.default for f in dataclasses.fields(TuneObjective)}
    _options.add_verdict(p)
    for name, flag in LIMIT_FLAGS.items():
        motor = "wheel" if name == "tau_w_max" else "pendulum"
        p.add_argument(
            flag,
            type=finite_float,
            metavar="VALUE",
            help=f"{motor} torque limit the objective judges (N·m): exceeding it is "
            f"penalised and not 'within limits'; it clips nothing (default {defaults[name]:g})",
        )
    p.add_argument(
        "--saturate",
        action="store_true",
        help="clip each motor at its judged limit (--limit-tau-w / --limit-tau-p), unless "
        "--tau-w-max / --tau-p-max sets its clip",
    )
    p.add_argument(
        "--weight",
        action="append",
        default=[],
        type=name_value,
        metavar="NAME=VALUE",
        help="an objective weight or scale, e.g. w_energy=0.05 (see TuneObjective; repeatable)",
    )
    p.add_argument(
        "--risk",
        default="mean",
        metavar="RISK",
        help="mean, cvar[:ALPHA] or softmax[:T] (default mean)",
    )


def _add_optimiser_options(p: argparse.ArgumentParser) -> None:
    for flag, kind, default, what in (
        ("--steps", positive_int, 60, "optimiser steps"),
        ("--batch", positive_int, 32, "scenarios per step"),
        ("--validation", positive_int, 256, "validation scenarios"),
        ("--eval-every", positive_int, 5, "validate every N steps"),
        ("--patience", nonnegative_int, 0, "stop after N validations without gain; 0: never"),
        ("--lr", finite_float, None, "Adam's peak rate on log-gains; on a policy's weights"),
        ("--clip", finite_float, 1.0, "gradient global-norm clip"),
    ):
        metavar = "VALUE" if kind is finite_float else "N"
        shown = f"{default:g}" if default is not None else "0.05, a policy's 0.005"
        p.add_argument(
            flag, type=kind, default=default, metavar=metavar, help=f"{what} (default {shown})"
        )
    _options.add_seed(p, default=0)
    p.add_argument("--tune", metavar="GAINS", help="comma-separated gains to tune (default all)")
    p.add_argument(
        "--smooth-sign-width",
        type=finite_float,
        metavar="VALUE",
        default=0.01,
        help="width of tanh(s/w) standing in for sign() in training (HSMC; default 0.01)",
    )
    p.add_argument(
        "--train-T", type=finite_float, metavar="VALUE", help="training horizon (s, default --T)"
    )
    p.add_argument(
        "--baseline",
        default="cmaes",
        choices=["cmaes", "openes", "snes", "pgpe", "none"],
        help="gradient-free baseline on the same budget: CMA-ES (pycma) or an evosax "
        "strategy (OpenAI-ES, SNES, PGPE; needs jaxchair[train]) (default cmaes)",
    )
    p.add_argument(
        "--popsize",
        type=positive_int,
        metavar="N",
        help="baseline population (default 4 + 3 ln n; even for evosax's)",
    )
    p.add_argument(
        "--baseline-batch",
        type=positive_int,
        metavar="N",
        default=8,
        help="scenarios per baseline candidate and generation (default 8)",
    )
    p.add_argument(
        "--estimator",
        default="first-order",
        metavar="NAME[:FIELD=VALUE,...]",
        help="the gradient estimator: first-order (default), short-horizon[:window_s=S,"
        "windows=N], zeroth-order[:sigma=S,samples=N,antithetic=BOOL] or blend[:sigma=S,"
        "samples=N,outlier=R]",
    )


def build_tune_job(args: argparse.Namespace) -> Any:
    """The `TuneJob` a `jaxchair tune` command line asks for (validated)."""
    from jaxchair.sim import SimConfig
    from jaxchair.studies.tune import ScenarioBox, TuneJob, TuneSettings

    config = _options.config_values(args)
    estimator = _estimator(args.estimator)
    objective = _objective(args, config.pop("theta_p_max", None))
    box = ScenarioBox(
        **_options.scenario_values(args),
        params=_options.plant_values(args),
        realism=_realism(args, objective),
    )
    settings = TuneSettings(
        steps=args.steps,
        batch=args.batch,
        validation=args.validation,
        eval_every=args.eval_every,
        patience=args.patience,
        seed=args.seed,
    )
    return TuneJob(
        controller=args.controller,
        box=box,
        objective=objective,
        settings=settings,
        risk=args.risk,
        learning_rate=args.lr if args.lr is not None else _default_lr(args.controller),
        clip_norm=args.clip,
        gains=_start_gains(args),
        names=tuple(n.strip() for n in args.tune.split(",")) if args.tune else None,
        smooth_sign_width=args.smooth_sign_width,
        train_T=args.train_T,
        baseline=args.baseline,
        popsize=args.popsize,
        baseline_batch=args.baseline_batch,
        motor_reaction=bool(args.motor_reaction),
        heldout=_heldout(args.heldout),
        config=SimConfig(**config),
        estimator=estimator,
    )


def _estimator(text: str) -> str:
    """`--estimator`'s canonical text (`parse_estimator`), or a one-line usage error."""
    from jaxchair.studies.tune import estimator_text, parse_estimator

    try:
        return estimator_text(parse_estimator(text))
    except ValueError as exc:
        raise UsageError(f"--estimator: {exc}") from None


def _objective(args: argparse.Namespace, theta_p_max: float | None) -> Any:
    """`TuneObjective` from `--weight`s, the judged limits and the pendulum range."""
    from jaxchair.studies.tune import TuneObjective

    weights = _options.once("--weight", args.weight)
    flags = {**LIMIT_FLAGS, "theta_p_max": "--theta-p-max", "verdict": "--verdict"}
    clash = sorted(set(weights) & set(flags))
    if clash:
        raise UsageError(f"--weight {clash[0]}: not a weight; give it as {flags[clash[0]]}")
    known = {f.name for f in dataclasses.fields(TuneObjective)} - set(flags)
    unknown = sorted(set(weights) - known)
    if unknown:
        raise UsageError(f"--weight: unknown {unknown}; known: {', '.join(sorted(known))}")
    for name, flag in LIMIT_FLAGS.items():
        value = getattr(args, flag.removeprefix("--").replace("-", "_"))
        if value is not None:
            weights[name] = value
    if theta_p_max is not None:
        weights["theta_p_max"] = theta_p_max
    return TuneObjective(**weights, verdict=args.verdict)


def _realism(args: argparse.Namespace, objective: Any) -> dict[str, Any]:
    """`ScenarioBox.realism` as its table of names (`realism_table`): the realism flags, a
    push flag's `LOW:HIGH` a range; `--saturate` clips at the judged limits."""
    realism = _options.realism_values(args)
    if args.saturate:
        for name in LIMIT_FLAGS:
            realism.setdefault(name, getattr(objective, name))
    return realism


POLICY_LEARNING_RATE = 0.005
"""`--lr`'s default for a policy: Adam moves each of ~10³ weights by about the rate a step,
and the log-gains' 0.05 would swing the residual torque by tens of N·m at once."""


def _default_lr(controller: str) -> float:
    from jaxchair.control import get_controller, is_policy

    try:
        policy = is_policy(get_controller(controller))
    except ValueError:  # an unknown name: TuneJob says so
        return 0.05
    return POLICY_LEARNING_RATE if policy else 0.05


def _start_gains(args: argparse.Namespace) -> dict[str, Any] | None:
    from jaxchair.control import get_controller, is_policy
    from jaxchair.io import gains_to_dict

    controller = get_controller(args.controller)
    if is_policy(controller) and len(args.gains) == 1:
        gains = _policy_start(args.gains[0], controller)
    else:
        gains = _options.one_gains_file(args.gains, controller)
    start = gains_to_dict(gains) if gains is not None else {}
    start.update(_options.once("--gain", args.gain))
    return start or None


def _policy_start(path: Path, controller: Any) -> Any:
    """A policy's starting gains from a policy file for it, or from its base LQI's gains
    file (those weights, the default network); a one-line error for any other file."""
    from jaxchair.io import read_gains_file

    found, gains = read_gains_file(path)
    base = controller.options["base"]
    if found.name == controller.name:
        return gains
    if found.name == base:
        return controller.make_gains(**{n: getattr(gains, n) for n in found.gain_names})
    raise UsageError(
        f"--gains: {str(path)!r} is for controller {found.name!r}; {controller.name} takes "
        f"a policy file for it or a gains file of its base {base!r}"
    )


def _heldout(text: str) -> tuple[int, int]:
    if text == "none":
        return (0, 0)
    match = re.fullmatch(r"(\d+)x(\d+)", text)
    if not match or min(int(match[1]), int(match[2])) < 2:
        raise UsageError(f"--heldout: expected NxM with N, M >= 2, or none; got {text!r}")
    return int(match[1]), int(match[2])


def run(args: argparse.Namespace) -> int:
    from jaxchair.runtime import use_cpu_cores
    from jaxchair.studies.tune import check_out_folder, check_tune_memory, run_tune_job

    if args.resume and args.overwrite:
        raise UsageError("--resume and --overwrite exclude each other")
    job = build_tune_job(args)
    check_tune_memory(job)
    _app.check_writable(args.out, "--out", folder=True)
    check_out_folder(args.out, job, args.overwrite, args.resume)
    use_cpu_cores(args.host_devices)
    log = _app.timed_log()
    return _app.run_stage(
        lambda: run_tune_job(
            job,
            args.out,
            overwrite=args.overwrite,
            resume=args.resume,
            progress=not args.quiet,
            log=log,
        ),
        lambda summary: _finish(args.out, summary),
        partial=f"what was written so far is in {args.out}/ (finish with --resume)",
    )


def _finish(out: Path, summary: dict[str, Any]) -> None:
    for label, m in summary["methods"].items():
        # Held-out numbers where there is a held-out grid, else the validation batch's.
        held, val = m.get("heldout"), m.get("validation", {})
        where, numbers = ("held-out", held) if held else ("validation", val)
        prefix = "" if held else "val_"
        parts = [
            f"{verdict} within limits {100 * numbers[f'{prefix}{verdict}_within_limits']:.1f} %"
            for verdict in ("balanced", "tracking")
            if f"{prefix}{verdict}_within_limits" in numbers
        ]
        # A policy's network by its widths, size and checksum (the weights: gains.json).
        print(f"{label}: {where} {', '.join(parts)}; gains {json.dumps(m['gains'])}")
    print(f"wrote {out / 'gains.json'}, {out / 'report.md'} and pictures in {out}/")
