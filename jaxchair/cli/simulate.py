"""`jaxchair simulate`: one scenario; its SPEC metrics as JSON, its trajectory to a file."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from typing import Any

from jaxchair.cli import _app, _options
from jaxchair.cli._app import UsageError
from jaxchair.cli._types import Grammar


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "simulate",
        help="simulate one scenario; trajectory to .npz or .nc, SPEC metrics as JSON",
        description="Simulate one scenario. Defaults: Case 1 inputs, pendulum model + QSMC.",
    )
    p.add_argument(
        "--model",
        choices=["conventional", "pendulum"],
        help="plant model (default: the controller's)",
    )
    p.add_argument(
        "--controller",
        metavar="NAME",
        help="hsmc, qsmc, lqr_cm, lqr_pm, lqi_cm, lqi_pm, policy_cm or policy_pm (default: the "
        "model's pairing; qsmc)",
    )
    p.add_argument("--case", type=int, choices=[1, 2], help="start from the paper's case inputs")
    _options.add_scenario_options(p, Grammar.VALUE)
    _options.add_config_options(p)
    _options.add_plant_options(p, Grammar.VALUE)
    _options.add_realism_options(p, Grammar.VALUE)
    _options.add_gains_options(p, Grammar.VALUE)
    _options.add_moved(
        p,
        "--seed",
        "the noise seed is --noise-seed, as in sweep (where --seed seeds the random design)",
    )
    _options.add_moved(
        p,
        "--plant-delta",
        "give the plant's own value instead: --plant NAME=VALUE (e.g. --plant l=0.35), "
        "as in sweep and tune",
    )
    p.add_argument(
        "--out",
        type=Path,
        metavar="FILE.npz|FILE.nc",
        help="write the trajectory here: NumPy .npz, or CF NetCDF .nc (MATLAB, Julia)",
    )
    p.add_argument(
        "--json", type=Path, metavar="FILE", help="write the metrics JSON here (default: stdout)"
    )
    p.set_defaults(run=run)


@dataclasses.dataclass(frozen=True)
class _Run:
    """A validated command line: `run_scenario`'s arguments and what the JSON reports."""

    call: dict[str, Any]
    inputs: dict[str, float]
    plant: dict[str, float]
    realism: dict[str, float]
    precision: str
    noise_seed: int


def run(args: argparse.Namespace) -> int:
    prepared = _prepare(args)

    def compute():
        from jaxchair.studies.runner import run_scenario

        return run_scenario(**prepared.call)

    return _app.run_stage(compute, lambda result: _report(args, prepared, result))


def _prepare(args: argparse.Namespace) -> _Run:
    """Everything the run needs, validated (exit 2 here, before any compute)."""
    import jax.numpy as jnp

    from jaxchair.sim import PAPER_CASES, SimConfig
    from jaxchair.studies.runner import resolve_pairing

    model, controller = resolve_pairing(args.model, args.controller)
    inputs = {**PAPER_CASES[args.case or 1], **_options.scenario_values(args)}
    nominal, deltas = _plant(args, inputs["delta_m_b"])
    config = _options.config_values(args)
    precision = config.pop("precision", "float64")
    noise_seed = 0 if args.noise_seed is None else args.noise_seed
    config = SimConfig(**config)
    realism, options = _realism(args, noise_seed, config.dt, deltas)
    _check_outputs(args)
    call = dict(
        model=model,
        controller=controller,
        **inputs,
        gains=_gains(args, controller),
        nominal=nominal,
        config=config,
        dtype=jnp.float64 if precision == "float64" else jnp.float32,
        record=args.out is not None,
        realism=options,
    )
    _check_run_memory(call)
    plant = _options.plant_values(args)
    return _Run(call, inputs, plant, realism, precision, noise_seed)


def _gains(args: argparse.Namespace, name: str) -> Any:
    """The paper's gains, or the `--gains` file's, with the `--gain` values over them."""
    from jaxchair.control import get_controller
    from jaxchair.io import gains_to_dict

    controller = get_controller(name)
    gains = _options.one_gains_file(args.gains, controller) or controller.default_gains
    if args.gain:
        gains = controller.make_gains(
            **{**gains_to_dict(gains), **_options.once("--gain", args.gain)}
        )
    return gains


def _plant(args: argparse.Namespace, delta_m_b: float) -> tuple[Any, dict[str, float]]:
    """The nominal parameters (`--param`) and the plant's changes to them (`--plant`)."""
    from jaxchair.physics import TABLE_2, perturbed

    nominal = TABLE_2.replace(**_options.nominal_values(args))
    # The run takes the plant as changes to the nominal model, as tune builds its plant.
    deltas = {k: v - getattr(nominal, k) for k, v in _options.plant_values(args).items()}
    # The plant must be physical too: validate it before compiling anything.
    perturbed(nominal, **{**deltas, "m_b": deltas.get("m_b", 0.0) + delta_m_b})
    return nominal, deltas


def _check_outputs(args: argparse.Namespace) -> None:
    from jaxchair.io import TRAJECTORY_SUFFIXES

    for target, what in ((args.out, "--out"), (args.json, "--json")):
        if target is not None:
            _app.check_writable(target, what)
    if args.out is not None and args.out.suffix.lower() not in TRAJECTORY_SUFFIXES:
        raise UsageError(
            f"--out {str(args.out)!r}: a trajectory file ends in .npz (NumPy) or .nc (NetCDF)"
        )


def _realism(
    args: argparse.Namespace, noise_seed: int, dt: float, plant_deltas: dict[str, float]
) -> tuple[dict[str, float], Any]:
    """The realism flags by name, and the `Realism` they make with the noise seed, the
    motor-reaction option and the plant's changes (`build_run` decides its stages)."""
    from jaxchair.sim import Realism, check_push_timing

    realism = _options.realism_values(args)
    check_push_timing(realism, dt)
    options = Realism(
        **realism,
        noise_seed=noise_seed,
        motor_reaction=bool(args.motor_reaction),
        plant_deltas=plant_deltas,
    )
    return realism, options


def _check_run_memory(call: dict[str, Any]) -> None:
    """A recorded trajectory and the delay buffer must fit in memory (said before computing)."""
    from jaxchair._validate import MEMORY_FRACTION, check_memory, physical_memory_bytes
    from jaxchair.studies.runner import run_memory_bytes

    config, record = call["config"], call["record"]
    # A recorded step is ~0.1 KiB: only a long run can come near the limit, so only a long
    # run pays for tracing its shapes.
    rough = config.n_steps * 1024 * record + config.delay_buffer_bytes(3, 8)
    if rough < 0.1 * MEMORY_FRACTION * (physical_memory_bytes() or 0):
        return
    keys = ("dtype", "realism")
    needed = run_memory_bytes(
        call["model"], call["controller"], config, record=record, **{k: call[k] for k in keys}
    )
    check_memory(f"this run ({config.n_steps} steps, --out trajectory)", needed)


def _report(args: argparse.Namespace, prepared: _Run, result: Any) -> None:
    from jaxchair.io import save_trajectory, to_jsonable, write_json

    doc = _document(prepared, result)
    if args.out is not None:
        info = {"model": result.model, "controller": result.controller}
        if args.out.suffix.lower() == ".nc":  # the run's description, for readers outside
            info["run"] = json.dumps(to_jsonable(doc), allow_nan=False)
        save_trajectory(args.out, result.trajectory, result.final_state, info)
        print(f"wrote trajectory {args.out}", file=sys.stderr)
    if args.json is not None:
        write_json(args.json, doc)
        print(f"wrote metrics {args.json}", file=sys.stderr)
    else:
        print(json.dumps(to_jsonable(doc), indent=2, allow_nan=False))


def _document(prepared: _Run, result: Any) -> dict[str, Any]:
    """The metrics JSON: the run's inputs, settings and SPEC metrics."""
    from jaxchair.io import gains_record
    from jaxchair.physics import PARAM_NAMES

    call, config = prepared.call, prepared.call["config"]
    return {
        "model": call["model"],
        "controller": call["controller"],
        "inputs": prepared.inputs,
        "gains": gains_record(call["gains"]),
        "params": {k: float(getattr(call["nominal"], k)) for k in PARAM_NAMES},
        "plant": prepared.plant,
        "config": {
            "T": config.T,
            "dt": config.dt,
            "control_every": config.control_every,
            "delay_periods": config.delay_periods,
            "theta_fall": config.theta_fall,
            "theta_p_max": config.theta_p_max,
            "motor_reaction": call["realism"].motor_reaction,
            "precision": prepared.precision,
            **prepared.realism,
            # The noise seed; named "seed" as in the golden outputs recorded before it moved.
            **({"seed": prepared.noise_seed} if call["realism"].has_noise else {}),
        },
        "metrics": result.metrics,
    }
