"""The `jaxchair` command line.

Input is validated completely before any compute; bad input exits with status 2 and one
line on stderr (no traceback). Entry points compute in float64 unless asked otherwise.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from jaxchair._validate import InputError
from jaxchair.runtime import enable_compilation_cache, use_cpu_cores, use_wide_vectors

DEFAULT_REPRODUCE_DIR = Path("jaxchair-results") / "reproduce"
DEFAULT_SWEEP_DIR = Path("jaxchair-results") / "sweep"
DEFAULT_BOUNDARY_DIR = Path("jaxchair-results") / "boundary"


class UsageError(Exception):
    """Bad command-line input: reported in one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, no usage dump
        raise UsageError(f"{self.prog}: {message}")


def finite_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite: {text!r}")
    return value


def _int_at_least(text: str, low: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < low:
        raise argparse.ArgumentTypeError(f"must be >= {low}: {text!r}")
    return value


def positive_int(text: str) -> int:
    return _int_at_least(text, 1)


def nonnegative_int(text: str) -> int:
    return _int_at_least(text, 0)


def seed(text: str) -> int:
    from jaxchair._validate import MAX_SEED

    value = _int_at_least(text, 0)
    if value > MAX_SEED:
        raise argparse.ArgumentTypeError(f"a seed must be < 2^32: {text!r}")
    return value


def host_devices(text: str) -> int:
    # XLA makes every host device up front: 10^5 of them hang the start for minutes.
    limit = max(8, 4 * (os.cpu_count() or 1))
    value = _int_at_least(text, 1)
    if value > limit:
        raise argparse.ArgumentTypeError(f"at most {limit} (4 per core): {text!r}")
    return value


def nonnegative_float(text: str) -> float:
    value = finite_float(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0: {text!r}")
    return value


def name_value(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    return name.strip(), finite_float(value)


def _add_sim_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--T", type=finite_float, default=20.0, help="horizon in s (default 20)")
    p.add_argument("--dt", type=finite_float, default=1e-3, help="RK4 step in s (default 0.001)")


def _noise_name(name: str) -> str:
    """`theta_b` or `noise_theta_b` -> `noise_theta_b` (a `Sensing` std's name)."""
    from jaxchair.sim._realism import NOISE_NAMES

    full = name if name.startswith("noise_") else f"noise_{name}"
    if full not in NOISE_NAMES:
        states = ", ".join(n.removeprefix("noise_") for n in NOISE_NAMES)
        raise UsageError(f"--noise: unknown state {name!r}; known: {states}")
    return full


def _add_sweep_inputs(p: argparse.ArgumentParser) -> None:
    """The flags that define a sweep's spec (shared by `sweep` and `boundary`)."""
    p.add_argument(
        "--spec", type=Path, metavar="FILE.toml", help="sweep spec file; flags below override it"
    )
    p.add_argument("--controllers", help="comma-separated controllers (default hsmc,qsmc)")
    p.add_argument("--theta-b0", metavar="START:STOP:COUNT|VALUE", help="initial pitch θ_b0 (rad)")
    p.add_argument(
        "--delta-m-b", metavar="START:STOP:COUNT|VALUE", help="body-mass uncertainty Δm_b (kg)"
    )
    p.add_argument(
        "--omega-d", metavar="START:STOP:COUNT|VALUE", help="desired wheel speed ω_d (rad/s)"
    )
    p.add_argument(
        "--axis",
        action="append",
        default=[],
        metavar="NAME=START:STOP:COUNT|NAME=VALUE",
        help="any other input: plant parameter (plant only) or gain (repeatable)",
    )
    p.add_argument(
        "--random",
        action="append",
        default=[],
        metavar="NAME=DIST:A:B",
        help="random axis: uniform:LOW:HIGH, lhs:LOW:HIGH or normal:MEAN:STD (repeatable)",
    )
    p.add_argument("--samples", type=positive_int, help="number of random samples")
    p.add_argument("--seed", type=seed, help="seed of the random design (default 0)")
    p.add_argument(
        "--param",
        type=name_value,
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="nominal physical parameter, plant and controller (repeatable)",
    )
    p.add_argument(
        "--gains",
        type=Path,
        action="append",
        default=[],
        metavar="FILE",
        help="gains JSON for a controller (repeatable)",
    )
    p.add_argument("--T", type=finite_float, help="horizon in s (default 20)")
    p.add_argument("--dt", type=finite_float, help="RK4 step in s (default 0.001)")
    p.add_argument(
        "--control-every", type=positive_int, help="controller period in steps (default 1)"
    )
    p.add_argument("--theta-fall", type=finite_float, help="fall threshold in rad (default π/2)")
    p.add_argument("--theta-p-max", type=finite_float, help="pendulum range in rad (default π/2)")
    p.add_argument(
        "--precision", choices=["float64", "float32"], help="floating precision (default float64)"
    )
    p.add_argument(
        "--motor-reaction",
        action="store_true",
        default=None,
        help="wheel motor reaction on the body",
    )
    for flag, what in (
        ("--tau-w-max", "wheel torque limit (N·m)"),
        ("--tau-p-max", "pendulum torque limit (N·m)"),
        ("--motor-lag", "motor time constant T_m (s)"),
    ):
        p.add_argument(flag, metavar="START:STOP:COUNT|VALUE", help=what)
    p.add_argument(
        "--noise",
        action="append",
        default=[],
        metavar="STATE=START:STOP:COUNT|STATE=STD",
        help="measurement noise std on a state (theta_b, ..., dtheta_p) (repeatable)",
    )
    p.add_argument("--noise-seed", type=seed, help="noise seed (default 0)")
    p.add_argument(
        "--delay-periods",
        type=nonnegative_int,
        help="measurement delay in control periods (default 0)",
    )
    p.add_argument(
        "--chunk-size",
        type=positive_int,
        help="scenarios per compiled call (default from the memory budget)",
    )
    p.add_argument(
        "--memory-budget-mb",
        type=finite_float,
        help="working-memory budget for a chunk (default 1024)",
    )


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="jaxchair", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--debug",
        action="store_true",
        help="show the traceback of an error (also JAXCHAIR_DEBUG=1)",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    rep = sub.add_parser(
        "reproduce",
        help="re-run the paper's Section 5: figures, summary.json, report.md",
        description="Re-run the paper's Cases 1 and 2 (CM+HSMC vs PM+QSMC) and check its claims.",
    )
    rep.add_argument(
        "--out",
        type=Path,
        help=f"output folder (default {DEFAULT_REPRODUCE_DIR}, with --variant NAME "
        f"{DEFAULT_REPRODUCE_DIR}-NAME)",
    )
    from jaxchair.studies.variants import VARIANTS

    rep.add_argument(
        "--variant",
        choices=list(VARIANTS),
        help="re-run on a less ideal chair: "
        + "; ".join(f"{v.name}: {v.description}" for v in VARIANTS.values()),
    )
    rep.add_argument(
        "--case", choices=["1", "2", "all"], default="all", help="which case (default all)"
    )
    _add_sim_options(rep)
    rep.add_argument(
        "--gains",
        type=Path,
        action="append",
        default=[],
        metavar="FILE",
        help="gains JSON for a controller (repeatable)",
    )
    rep.set_defaults(func=cmd_reproduce)

    sim = sub.add_parser(
        "simulate",
        help="simulate one scenario; trajectory to .npz, SPEC metrics as JSON",
        description="Simulate one scenario. Defaults: Case 1 inputs, pendulum model + QSMC.",
    )
    sim.add_argument(
        "--model",
        choices=["conventional", "pendulum"],
        help="plant model (default: the controller's)",
    )
    sim.add_argument(
        "--controller",
        help="hsmc, qsmc, lqr_cm or lqr_pm (default: the model's pairing; qsmc)",
    )
    sim.add_argument("--case", type=int, choices=[1, 2], help="start from the paper's case inputs")
    sim.add_argument(
        "--theta-b0", type=finite_float, help="initial pitch θ_b0 in rad (default 0.2)"
    )
    sim.add_argument(
        "--omega-d", type=finite_float, help="desired wheel speed ω_d in rad/s (default 20)"
    )
    sim.add_argument(
        "--delta-m-b",
        type=finite_float,
        help="body-mass uncertainty Δm_b in kg, plant only (default 0)",
    )
    _add_sim_options(sim)
    sim.add_argument(
        "--control-every",
        type=positive_int,
        default=1,
        help="controller period in steps (default 1)",
    )
    sim.add_argument(
        "--theta-fall",
        type=finite_float,
        default=math.pi / 2,
        help="fall threshold |θ_b| in rad (default π/2)",
    )
    sim.add_argument(
        "--theta-p-max",
        type=finite_float,
        default=math.pi / 2,
        help="pendulum range max|θ_p| in rad (default π/2)",
    )
    sim.add_argument("--gains", type=Path, metavar="FILE", help="gains JSON (SPEC format)")
    sim.add_argument(
        "--gain",
        type=name_value,
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="set one gain (repeatable; after --gains)",
    )
    sim.add_argument(
        "--param",
        type=name_value,
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="physical parameter for plant and nominal model (repeatable)",
    )
    sim.add_argument(
        "--plant-delta",
        type=name_value,
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="additive plant-only perturbation (repeatable)",
    )
    sim.add_argument(
        "--motor-reaction",
        action="store_true",
        help="wheel motor reaction acts on the body (SPEC option)",
    )
    sim.add_argument(
        "--tau-w-max", type=nonnegative_float, help="wheel torque limit |τ_w| in N·m (default none)"
    )
    sim.add_argument(
        "--tau-p-max",
        type=nonnegative_float,
        help="pendulum torque limit |τ_p| in N·m (default none)",
    )
    sim.add_argument(
        "--motor-lag",
        type=nonnegative_float,
        help="motor time constant T_m in s, first-order lag (default 0: none)",
    )
    sim.add_argument(
        "--noise",
        type=name_value,
        action="append",
        default=[],
        metavar="STATE=STD",
        help="measurement noise std on theta_b, theta_w, theta_p (rad) or dtheta_b, dtheta_w, "
        "dtheta_p (rad/s) (repeatable; default none)",
    )
    sim.add_argument("--seed", type=seed, default=0, help="noise seed (default 0)")
    sim.add_argument(
        "--delay-periods",
        type=nonnegative_int,
        default=0,
        help="measurement delay in control periods (default 0)",
    )
    sim.add_argument(
        "--precision",
        choices=["float64", "float32"],
        default="float64",
        help="floating precision (default float64)",
    )
    sim.add_argument(
        "--out",
        type=Path,
        metavar="FILE.npz|FILE.nc",
        help="write the trajectory here: NumPy .npz, or CF NetCDF .nc (MATLAB, Julia)",
    )
    sim.add_argument(
        "--json", type=Path, metavar="FILE", help="write the metrics JSON here (default: stdout)"
    )
    sim.set_defaults(func=cmd_simulate)

    sw = sub.add_parser(
        "sweep",
        help="Monte Carlo / grid sweep: labelled dataset (NetCDF), stability and power maps",
        description="Sweep scenario inputs, plant parameters or gains for one or more controllers. "
        "A value START:STOP:COUNT makes a grid axis, a single value a fixed input.",
    )
    _add_sweep_inputs(sw)
    sw.add_argument(
        "--out",
        type=Path,
        default=DEFAULT_SWEEP_DIR,
        help=f"output folder (default {DEFAULT_SWEEP_DIR})",
    )
    sw.add_argument("--resume", action="store_true", help="finish an interrupted run in --out")
    sw.add_argument("--overwrite", action="store_true", help="replace the run in --out")
    sw.add_argument("--quiet", action="store_true", help="no progress bar")
    sw.add_argument(
        "--host-devices",
        type=host_devices,
        help="CPU cores to shard over as JAX host devices (default: all)",
    )
    sw.add_argument("--x", help="map x axis (default the first axis)")
    sw.add_argument("--y", help="map y axis (default the second axis)")
    sw.add_argument(
        "--coordinator", metavar="HOST:PORT", help="multi-process run: jax.distributed coordinator"
    )
    sw.add_argument(
        "--num-processes", type=positive_int, help="multi-process run: number of processes"
    )
    sw.add_argument(
        "--process-id", type=nonnegative_int, help="multi-process run: this process's index"
    )
    sw.set_defaults(func=cmd_sweep)

    be = sub.add_parser(
        "bench",
        help="throughput of the sweep engine vs NumPy and scipy baselines (table + JSON)",
        description="Time jaxchair's sweep engine (PM + QSMC, metrics-only) against a vectorized "
        "NumPy implementation and a per-scenario scipy solve_ivp loop, after checking all agree; "
        "then sweep the 121 x 71 stability grid in float64 and float32, compile again from the "
        "persistent cache, and run a 10^6-scenario sweep in a fresh process, and judge every "
        "issue-5 target (about 2 minutes on 2 cores).",
    )
    be.add_argument("--quick", action="store_true", help="tiny batches and horizons (smoke run)")
    be.add_argument(
        "--out",
        type=Path,
        default=Path("jaxchair-results") / "bench.json",
        help="JSON file (default jaxchair-results/bench.json)",
    )
    be.add_argument(
        "--host-devices", type=host_devices, help="XLA host devices (default: the core count)"
    )
    be.set_defaults(func=cmd_bench)

    bo = sub.add_parser(
        "boundary",
        help="the balanced region's boundary by bisection along lines (far fewer runs than a grid)",
        description="Find where `balanced` changes along one axis (--search) for every line "
        "of the other grid axes: a coarse scan (the search axis's START:STOP:COUNT) brackets "
        "each change, bisection narrows it to --tol. Takes the sweep flags.",
    )
    _add_sweep_inputs(bo)
    bo.add_argument("--search", required=True, help="the axis to bisect along, e.g. delta_m_b")
    bo.add_argument("--tol", type=finite_float, required=True, help="bisection tolerance")
    bo.add_argument(
        "--out",
        type=Path,
        default=DEFAULT_BOUNDARY_DIR,
        help=f"output folder (default {DEFAULT_BOUNDARY_DIR})",
    )
    bo.add_argument(
        "--overwrite", action="store_true", help="replace the boundary --out already holds"
    )
    bo.add_argument("--quiet", action="store_true", help="no progress bar")
    bo.add_argument(
        "--host-devices",
        type=host_devices,
        help="CPU cores to shard over as JAX host devices (default: all)",
    )
    bo.set_defaults(func=cmd_boundary)

    _add_tune_parser(sub)

    pl = sub.add_parser("plot", help="redraw a sweep's maps from its saved dataset (no recompute)")
    pl.add_argument("folder", type=Path, help="a sweep output folder (or its sweep.nc)")
    pl.add_argument("--out", type=Path, help="where to write the pictures (default the folder)")
    pl.add_argument("--x", help="map x axis")
    pl.add_argument("--y", help="map y axis")
    pl.set_defaults(func=cmd_plot)
    for command in sub.choices.values():  # --debug after the command too
        command.add_argument(
            "--debug", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS
        )
    return parser


def _check_writable_target(path: Path, what: str, folder: bool = False) -> None:
    from jaxchair.io._files import check_writable

    check_writable(path, what, folder=folder)


def _load_gains_files(paths: Sequence[Path]) -> dict[str, Any]:
    """Controller name -> gains, from gains files that each name their controller."""
    from jaxchair.io._files import read_gains_file

    out: dict[str, Any] = {}
    for path in paths:
        controller, gains = read_gains_file(path)
        if controller.name in out:
            raise UsageError(f"--gains: two files for controller {controller.name!r}")
        out[controller.name] = gains
    return out


def cmd_reproduce(args: argparse.Namespace) -> int:
    from jaxchair.sim._config import SimConfig
    from jaxchair.studies.reproduce import PAIRS, get_variant, reproduce, variant_options

    SimConfig(T=args.T, dt=args.dt)  # validate before any compute
    if args.variant is not None:  # its control period must divide T too
        variant_options(get_variant(args.variant), args.T, args.dt)
    gains = _load_gains_files(args.gains)
    paired = [c for _, c in PAIRS]
    for name in gains:
        if name not in paired:
            raise UsageError(
                f"--gains: the file for {name!r} does not apply: reproduce runs {' and '.join(paired)}"
            )
    cases = (1, 2) if args.case == "all" else (int(args.case),)
    if args.out is None:  # a variant never writes into the paper's reproduction
        args.out = (
            DEFAULT_REPRODUCE_DIR
            if args.variant is None
            else DEFAULT_REPRODUCE_DIR.with_name(f"{DEFAULT_REPRODUCE_DIR.name}-{args.variant}")
        )
    _check_writable_target(args.out, "--out", folder=True)
    start = time.perf_counter()

    def log(msg: str) -> None:
        print(f"[{time.perf_counter() - start:6.1f} s] {msg}", file=sys.stderr, flush=True)

    return _computing(
        lambda: reproduce(
            args.out,
            cases=cases,
            T=args.T,
            dt=args.dt,
            gains=gains,
            log=log,
            variant=args.variant,
        ),
        lambda _: print(
            f"wrote {args.out / 'report.md'}, {args.out / 'summary.json'} and figures in {args.out}/"
        ),
        partial=f"what was written is in {args.out}/",
    )


def cmd_simulate(args: argparse.Namespace) -> int:
    import jax.numpy as jnp

    from jaxchair.control import get_controller
    from jaxchair.io._files import (
        TRAJECTORY_SUFFIXES,
        gains_to_dict,
        load_gains,
        save_trajectory,
        to_jsonable,
        write_json,
    )
    from jaxchair.physics._params import PARAM_NAMES, TABLE_2, perturbed
    from jaxchair.sim._config import SimConfig
    from jaxchair.sim._loop import PAPER_CASES
    from jaxchair.sim._realism import ACTUATOR_NAMES
    from jaxchair.studies.runner import resolve_pairing, run_scenario
    from jaxchair.studies.spec import realism_objects

    model, controller_name = resolve_pairing(args.model, args.controller)
    controller = get_controller(controller_name)
    inputs = dict(PAPER_CASES[args.case or 1])
    for key in ("theta_b0", "omega_d", "delta_m_b"):
        if getattr(args, key) is not None:
            inputs[key] = getattr(args, key)
    gains = load_gains(args.gains, controller) if args.gains else controller.default_gains
    if args.gain:
        gains = controller.make_gains(**{**gains_to_dict(gains), **dict(args.gain)})
    for name, _ in args.param + args.plant_delta:
        if name not in PARAM_NAMES:
            raise UsageError(
                f"unknown physical parameter {name!r}; known: {', '.join(PARAM_NAMES)}"
            )
    nominal = TABLE_2.replace(**dict(args.param))
    plant_deltas = dict(args.plant_delta)
    config = SimConfig(
        T=args.T,
        dt=args.dt,
        control_every=args.control_every,
        delay_periods=args.delay_periods,
        theta_fall=args.theta_fall,
        theta_p_max=args.theta_p_max,
    )
    realism = {
        "tau_w_max": args.tau_w_max,
        "tau_p_max": args.tau_p_max,
        "motor_lag": args.motor_lag,
    }
    realism = {k: v for k, v in realism.items() if v is not None}
    noise = {_noise_name(name): std for name, std in args.noise}
    realism.update(noise)
    actuators, sensing = realism_objects(
        realism,
        actuators=any(k in realism for k in ACTUATOR_NAMES),
        noise=any(v != 0 for v in noise.values()),
        key=args.seed,  # a seed: the key is made only if there is noise
    )
    # The plant must be physical too: validate it before compiling anything.
    perturbed(
        nominal, **{**plant_deltas, "m_b": plant_deltas.get("m_b", 0.0) + inputs["delta_m_b"]}
    )
    for target, what in ((args.out, "--out"), (args.json, "--json")):
        if target is not None:
            _check_writable_target(target, what)
    if args.out is not None and args.out.suffix.lower() not in TRAJECTORY_SUFFIXES:
        raise UsageError(
            f"--out {str(args.out)!r}: a trajectory file ends in .npz (NumPy) or .nc (NetCDF)"
        )
    dtype = jnp.float64 if args.precision == "float64" else jnp.float32
    _check_run_memory(model, controller_name, config, args, dtype, actuators, sensing)

    def compute():
        return run_scenario(
            model,
            controller_name,
            **inputs,
            gains=gains,
            nominal=nominal,
            plant_deltas=plant_deltas,
            config=config,
            motor_reaction=args.motor_reaction,
            dtype=dtype,
            record=args.out is not None,
            actuators=actuators,
            sensing=sensing,
        )

    def report(result) -> None:
        doc = {
            "model": model,
            "controller": controller_name,
            "inputs": inputs,
            "gains": gains_to_dict(gains),
            "params": {k: float(getattr(nominal, k)) for k in PARAM_NAMES},
            "plant_deltas": plant_deltas,
            "config": {
                "T": config.T,
                "dt": config.dt,
                "control_every": config.control_every,
                "delay_periods": config.delay_periods,
                "theta_fall": config.theta_fall,
                "theta_p_max": config.theta_p_max,
                "motor_reaction": args.motor_reaction,
                "precision": args.precision,
                **realism,
                **({"seed": args.seed} if sensing is not None else {}),
            },
            "metrics": result.metrics,
        }
        if args.out is not None:
            info = {"model": model, "controller": controller_name}
            if args.out.suffix.lower() == ".nc":  # the run's description, for readers outside
                info["run"] = json.dumps(to_jsonable(doc), allow_nan=False)
            save_trajectory(args.out, result.trajectory, result.final_state, info)
            print(f"wrote trajectory {args.out}", file=sys.stderr)
        if args.json is not None:
            write_json(args.json, doc)
            print(f"wrote metrics {args.json}", file=sys.stderr)
        else:
            print(json.dumps(to_jsonable(doc), indent=2, allow_nan=False))

    return _computing(compute, report)


def _check_run_memory(model, controller, config, args, dtype, actuators, sensing) -> None:
    """A recorded trajectory and the delay buffer must fit in memory (said before computing)."""
    from jaxchair._validate import MEMORY_FRACTION, check_memory, physical_memory_bytes
    from jaxchair.studies.runner import run_memory_bytes

    # A recorded step is ~0.1 KiB: only a long run can come near the limit, so only a long
    # run pays for tracing its shapes.
    rough = config.n_steps * 1024 * (args.out is not None) + config.delay_buffer_bytes(3, 8)
    if rough < 0.1 * MEMORY_FRACTION * (physical_memory_bytes() or 0):
        return
    needed = run_memory_bytes(
        model,
        controller,
        config,
        record=args.out is not None,
        dtype=dtype,
        motor_reaction=args.motor_reaction,
        actuators=actuators,
        sensing=sensing,
    )
    check_memory(f"this run ({config.n_steps} steps, --out trajectory)", needed)


def _axis_value(flag: str, name: str, text: str, grid: list, fixed: dict) -> None:
    parts = text.split(":")
    try:
        if len(parts) == 3:
            count = int(parts[2])
            grid.append(
                {
                    "name": name,
                    "start": finite_float(parts[0]),
                    "stop": finite_float(parts[1]),
                    "count": count,
                }
            )
        elif len(parts) == 1:
            fixed[name] = finite_float(parts[0])
        else:
            raise ValueError
    except (ValueError, argparse.ArgumentTypeError):
        raise UsageError(
            f"{flag}: expected START:STOP:COUNT or a single value, got {text!r}"
        ) from None


def build_sweep_spec(args: argparse.Namespace) -> Any:
    """The `SweepSpec` of `jaxchair sweep`: a TOML file, if given, overridden by flags."""
    from jaxchair.studies.spec import SweepSpec, read_spec_toml

    base = read_spec_toml(args.spec) if args.spec else {}
    grid: list[dict] = []
    fixed: dict[str, float] = {}
    for flag, name in (
        ("--theta-b0", "theta_b0"),
        ("--delta-m-b", "delta_m_b"),
        ("--omega-d", "omega_d"),
        ("--tau-w-max", "tau_w_max"),
        ("--tau-p-max", "tau_p_max"),
        ("--motor-lag", "motor_lag"),
    ):
        value = getattr(args, name)
        if value is not None:
            _axis_value(flag, name, value, grid, fixed)
    for text in args.noise:
        name, sep, value = text.partition("=")
        if not sep or not name:
            raise UsageError(f"--noise: expected STATE=START:STOP:COUNT or STATE=STD, got {text!r}")
        _axis_value("--noise", _noise_name(name.strip()), value, grid, fixed)
    for text in args.axis:
        name, sep, value = text.partition("=")
        if not sep or not name:
            raise UsageError(f"--axis: expected NAME=START:STOP:COUNT or NAME=VALUE, got {text!r}")
        _axis_value("--axis", name.strip(), value, grid, fixed)
    random = []
    for text in args.random:
        name, sep, value = text.partition("=")
        parts = value.split(":")
        if not sep or len(parts) != 3:
            raise UsageError(f"--random: expected NAME=DIST:A:B, got {text!r}")
        try:
            random.append(
                {
                    "name": name.strip(),
                    "distribution": parts[0],
                    "a": finite_float(parts[1]),
                    "b": finite_float(parts[2]),
                }
            )
        except argparse.ArgumentTypeError as exc:
            raise UsageError(f"--random {text!r}: {exc}") from None
    d = dict(base)
    if grid or random:  # axes given as flags replace the file's design
        d["grid"], d["random"] = grid, random
        d.setdefault("samples", 0)
    if fixed:
        d["fixed"] = {**d.get("fixed", {}), **fixed}
    if args.param:
        d["params"] = {**d.get("params", {}), **dict(args.param)}
    if args.controllers is not None:
        d["controllers"] = tuple(c.strip() for c in args.controllers.split(",") if c.strip())
    if args.gains:
        gains = _load_gains_files(args.gains)
        from jaxchair.io._files import gains_to_dict

        d["gains"] = {**d.get("gains", {}), **{c: gains_to_dict(g) for c, g in gains.items()}}
    for key in (
        "samples",
        "seed",
        "T",
        "dt",
        "control_every",
        "delay_periods",
        "noise_seed",
        "theta_fall",
        "theta_p_max",
        "precision",
        "motor_reaction",
        "chunk_size",
        "memory_budget_mb",
    ):
        value = getattr(args, key)
        if value is not None:
            d[key] = value
    if not (d.get("grid") or d.get("random")):
        raise UsageError(
            "no axis to sweep: give e.g. --theta-b0 -0.6:0.6:121 or --random theta_b0=uniform:-0.6:0.6 --samples 1000"
        )
    return SweepSpec.from_dict(d)


def _check_map_axes(args: argparse.Namespace, spec: Any) -> None:
    for flag in ("x", "y"):
        name = getattr(args, flag)
        if name is not None and name not in spec.axes:
            raise UsageError(f"--{flag} {name!r} is not a swept axis; axes: {', '.join(spec.axes)}")
    from jaxchair.plotting import default_map_axes

    x, y = default_map_axes(spec.axes, args.x, args.y)
    if x == y:
        raise UsageError(f"--x and --y are both {x!r}: a map needs two different axes")


def cmd_sweep(args: argparse.Namespace) -> int:
    spec = build_sweep_spec(args)
    _check_map_axes(args, spec)
    if args.resume and args.overwrite:
        raise UsageError("--resume and --overwrite exclude each other")
    distributed = (args.coordinator, args.num_processes, args.process_id)
    if any(v is not None for v in distributed) and not all(v is not None for v in distributed):
        raise UsageError(
            "a multi-process run needs --coordinator, --num-processes and --process-id"
        )
    if args.process_id is not None and not 0 <= args.process_id < args.num_processes:
        raise UsageError(
            f"--process-id must be in [0, {args.num_processes}), got {args.process_id}"
        )
    from jaxchair.studies.sweep import prepare_folder_check

    _check_writable_target(args.out, "--out", folder=True)
    prepare_folder_check(args.out, spec, resume=args.resume, overwrite=args.overwrite)
    use_cpu_cores(args.host_devices)

    def compute():
        from jaxchair.plotting import sweep_summary_lines, write_sweep_figures
        from jaxchair.studies.sweep import run_sweep

        kwargs: dict[str, Any] = {}
        if args.coordinator is not None:
            import jax
            from jax.experimental import multihost_utils

            jax.distributed.initialize(
                coordinator_address=args.coordinator,
                num_processes=args.num_processes,
                process_id=args.process_id,
            )
            kwargs = {
                "process_index": jax.process_index(),
                "process_count": jax.process_count(),
                "barrier": multihost_utils.sync_global_devices,
            }
        start = time.perf_counter()
        ds = run_sweep(
            spec,
            args.out,
            resume=args.resume,
            overwrite=args.overwrite,
            progress=not args.quiet,
            **kwargs,
        )
        if kwargs.get("process_index", 0) == 0:
            write_sweep_figures(ds, args.out, args.x, args.y)
            for line in sweep_summary_lines(ds):
                print(line)
            print(
                f"wrote {args.out / 'sweep.nc'} and maps in {args.out}/ ({time.perf_counter() - start:.1f} s)"
            )
        return ds

    return _computing(
        compute,
        lambda _: None,
        partial=f"finished chunks are kept in {args.out}/ (finish with --resume)",
    )


DEFAULT_TUNE_DIR = Path("jaxchair-results") / "tune"


def _add_tune_parser(sub: Any) -> None:
    tu = sub.add_parser(
        "tune",
        help="refine a controller's gains by gradient descent through the simulator",
        description="Refine gains by gradient descent (Adam) on a robust objective over a box "
        "of scenarios; compare with CMA-ES on the same budget; map paper, tuned and baseline "
        "gains on a held-out grid. Writes gains.json (readable by --gains), histories, "
        "maps, summary.json and report.md.",
    )
    tu.add_argument("--controller", default="qsmc", help="controller to tune (default qsmc)")
    tu.add_argument(
        "--theta-b0", default="-0.6:0.6", metavar="LOW:HIGH|VALUE", help="θ_b0 range (rad)"
    )
    tu.add_argument(
        "--delta-m-b", default="-30:40", metavar="LOW:HIGH|VALUE", help="Δm_b range (kg)"
    )
    tu.add_argument(
        "--omega-d", default="10", metavar="LOW:HIGH|VALUE", help="ω_d (rad/s, default 10)"
    )
    tu.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=LOW:HIGH",
        help="a plant-only physical parameter range, e.g. l=0.25:0.35 (repeatable)",
    )
    tu.add_argument(
        "--tau-w-max", type=finite_float, default=150.0, help="wheel motor limit (N·m, default 150)"
    )
    tu.add_argument(
        "--tau-p-max",
        type=finite_float,
        default=50.0,
        help="pendulum motor limit (N·m, default 50)",
    )
    tu.add_argument(
        "--weight",
        action="append",
        default=[],
        type=name_value,
        metavar="NAME=VALUE",
        help="an objective weight or scale, e.g. w_energy=0.05 (see TuneObjective; repeatable)",
    )
    tu.add_argument(
        "--risk", default="mean", help="mean, cvar[:ALPHA] or softmax[:T] (default mean)"
    )
    tu.add_argument("--steps", type=positive_int, default=60, help="optimiser steps (default 60)")
    tu.add_argument(
        "--batch", type=positive_int, default=32, help="scenarios per step (default 32)"
    )
    tu.add_argument(
        "--validation", type=positive_int, default=256, help="validation scenarios (default 256)"
    )
    tu.add_argument(
        "--eval-every", type=positive_int, default=5, help="validate every N steps (default 5)"
    )
    tu.add_argument(
        "--patience",
        type=nonnegative_int,
        default=0,
        help="stop after N validations without gain (0: never)",
    )
    tu.add_argument("--seed", type=seed, default=0, help="root of every random key (default 0)")
    tu.add_argument(
        "--lr", type=finite_float, default=0.05, help="Adam's peak rate on log-gains (default 0.05)"
    )
    tu.add_argument(
        "--clip", type=finite_float, default=1.0, help="gradient global-norm clip (default 1)"
    )
    tu.add_argument(
        "--gains", type=Path, metavar="FILE", help="start from these gains (default the paper's)"
    )
    tu.add_argument("--tune", metavar="NAMES", help="comma-separated gains to tune (default all)")
    tu.add_argument(
        "--smooth-sign-width",
        type=finite_float,
        default=0.01,
        help="width of tanh(s/w) standing in for sign() in training (HSMC; default 0.01)",
    )
    tu.add_argument(
        "--T", type=finite_float, default=20.0, help="horizon of validation and held-out maps (s)"
    )
    tu.add_argument("--train-T", type=finite_float, help="training horizon (s, default --T)")
    tu.add_argument("--dt", type=finite_float, default=1e-3, help="RK4 step in s (default 0.001)")
    tu.add_argument(
        "--baseline", default="cmaes", choices=["cmaes", "none"], help="gradient-free baseline"
    )
    tu.add_argument("--popsize", type=positive_int, help="CMA-ES population (default pycma's)")
    tu.add_argument(
        "--baseline-batch",
        type=positive_int,
        default=8,
        help="scenarios per CMA-ES candidate and generation (default 8)",
    )
    tu.add_argument(
        "--saturate",
        action="store_true",
        help="clip the applied torques at --tau-w-max / --tau-p-max (real saturation) in "
        "training, validation and maps; without it the limits judge the runs only",
    )
    tu.add_argument("--motor-lag", type=nonnegative_float, help="motor time constant T_m (s)")
    tu.add_argument(
        "--noise",
        type=name_value,
        action="append",
        default=[],
        metavar="STATE=STD",
        help="measurement noise std on theta_b, ..., dtheta_p (repeatable; fresh per scenario)",
    )
    tu.add_argument("--control-every", type=positive_int, default=1, help="control period in dt")
    tu.add_argument(
        "--delay-periods", type=nonnegative_int, default=0, help="measurement delay (periods)"
    )
    tu.add_argument("--motor-reaction", action="store_true", help="motor reaction on the body")
    tu.add_argument(
        "--heldout",
        default="121x71",
        metavar="NxM|none",
        help="held-out grid over θ_b0 × Δm_b (default 121x71)",
    )
    tu.add_argument(
        "--out",
        type=Path,
        default=DEFAULT_TUNE_DIR,
        help=f"output folder (default {DEFAULT_TUNE_DIR})",
    )
    tu.add_argument("--overwrite", action="store_true", help="replace the run in --out")
    tu.add_argument("--quiet", action="store_true", help="no progress bars")
    tu.add_argument("--host-devices", type=host_devices, help="CPU cores to use (default all)")
    tu.set_defaults(func=cmd_tune)


def _range(flag: str, text: str) -> tuple[float, float] | float:
    parts = text.split(":")
    try:
        if len(parts) == 1:
            return finite_float(parts[0])
        if len(parts) == 2:
            return finite_float(parts[0]), finite_float(parts[1])
    except argparse.ArgumentTypeError:
        pass
    raise UsageError(f"{flag}: expected LOW:HIGH or a single value, got {text!r}")


def build_tune_job(args: argparse.Namespace) -> Any:
    """The `TuneJob` a `jaxchair tune` command line asks for (validated)."""
    import dataclasses

    from jaxchair.control import get_controller
    from jaxchair.io._files import gains_to_dict, load_gains
    from jaxchair.studies.tune import ScenarioBox, TuneObjective, TuneSettings
    from jaxchair.studies.tune_job import TuneJob

    controller = get_controller(args.controller)
    params = {}
    for item in args.param:
        name, sep, value = item.partition("=")
        if not sep:
            raise UsageError(f"--param: expected NAME=LOW:HIGH, got {item!r}")
        params[name.strip()] = _range(f"--param {name}", value)
    realism = {_noise_name(name): std for name, std in args.noise}
    if args.saturate:
        realism.update(tau_w_max=args.tau_w_max, tau_p_max=args.tau_p_max)
    if args.motor_lag is not None:
        realism["motor_lag"] = args.motor_lag
    box = ScenarioBox(
        theta_b0=_range("--theta-b0", args.theta_b0),
        delta_m_b=_range("--delta-m-b", args.delta_m_b),
        omega_d=_range("--omega-d", args.omega_d),
        params=params,
        realism=realism,
    )
    known = {f.name for f in dataclasses.fields(TuneObjective)}
    weights = dict(args.weight)
    unknown = sorted(set(weights) - known)
    if unknown:
        raise UsageError(f"--weight: unknown {unknown}; known: {', '.join(sorted(known))}")
    objective = TuneObjective(tau_w_max=args.tau_w_max, tau_p_max=args.tau_p_max, **weights)
    settings = TuneSettings(
        steps=args.steps,
        batch=args.batch,
        validation=args.validation,
        eval_every=args.eval_every,
        patience=args.patience,
        seed=args.seed,
    )
    if args.heldout == "none":
        heldout = (0, 0)
    else:
        match = re.fullmatch(r"(\d+)x(\d+)", args.heldout)
        if not match or min(int(match[1]), int(match[2])) < 2:
            raise UsageError(
                f"--heldout: expected NxM with N, M >= 2, or none; got {args.heldout!r}"
            )
        heldout = (int(match[1]), int(match[2]))
    gains = gains_to_dict(load_gains(args.gains, controller)) if args.gains else None
    names = tuple(n.strip() for n in args.tune.split(",")) if args.tune else None
    return TuneJob(
        controller=args.controller,
        box=box,
        objective=objective,
        settings=settings,
        risk=args.risk,
        learning_rate=args.lr,
        clip_norm=args.clip,
        gains=gains,
        names=names,
        smooth_sign_width=args.smooth_sign_width,
        T=args.T,
        train_T=args.train_T,
        dt=args.dt,
        baseline=args.baseline,
        popsize=args.popsize,
        baseline_batch=args.baseline_batch,
        control_every=args.control_every,
        delay_periods=args.delay_periods,
        motor_reaction=args.motor_reaction,
        heldout=heldout,
    )


def cmd_tune(args: argparse.Namespace) -> int:
    from jaxchair.studies.tune_job import check_out_folder, check_tune_memory, run_tune_job

    job = build_tune_job(args)
    check_tune_memory(job)
    _check_writable_target(args.out, "--out", folder=True)
    check_out_folder(args.out, job, args.overwrite)
    use_cpu_cores(args.host_devices)
    start = time.perf_counter()

    def log(msg: str) -> None:
        print(f"[{time.perf_counter() - start:6.1f} s] {msg}", file=sys.stderr, flush=True)

    def finish(summary: dict) -> None:
        for label, m in summary["methods"].items():
            held = m.get("heldout", {}).get("balanced_within_limits")
            val = m.get("validation", {}).get("val_balanced_within_limits")
            where = (
                f"held-out {100 * held:.1f} %"
                if held is not None
                else f"validation {100 * val:.1f} %"
            )
            print(f"{label}: balanced within limits, {where}; gains {json.dumps(m['gains'])}")
        print(
            f"wrote {args.out / 'gains.json'}, {args.out / 'report.md'} and pictures in {args.out}/"
        )

    return _computing(
        lambda: run_tune_job(
            job, args.out, overwrite=args.overwrite, progress=not args.quiet, log=log
        ),
        finish,
        partial=f"what was written so far is in {args.out}/",
    )


def cmd_boundary(args: argparse.Namespace) -> int:
    for flag in ("resume", "overwrite", "x", "y", "coordinator", "num_processes", "process_id"):
        setattr(args, flag, getattr(args, flag, None))
    spec = build_sweep_spec(args)
    if args.search not in spec.axes:
        raise UsageError(
            f"--search {args.search!r} is not a swept axis; axes: {', '.join(spec.axes)}"
        )
    from jaxchair.studies.boundary import check_boundary

    check_boundary(spec, args.search, args.tol)  # before any compute, as every input
    from jaxchair.io._store import FolderLock, boundary_inventory, check_folder, clean, probe_lock

    # Its two files are recomputed whole: a folder holding them is rewritten with
    # --overwrite; one holding anything else, or in use by another run, is refused.
    _check_writable_target(args.out, "--out", folder=True)
    if args.out.is_dir():
        probe_lock(args.out)
    check_folder(args.out, boundary_inventory())
    if (args.out / "boundary.nc").exists() and not args.overwrite:
        raise UsageError(
            f"--out {str(args.out)!r} already holds a boundary; use --overwrite to replace it"
        )
    use_cpu_cores(args.host_devices)

    def compute():
        from jaxchair.plotting import plot_boundary_map
        from jaxchair.studies.boundary import find_boundary
        from jaxchair.studies.sweep import save_dataset

        start = time.perf_counter()
        with FolderLock(args.out, "jaxchair boundary"):
            clean(args.out, boundary_inventory(), results=False)  # a killed run's temp files
            ds = find_boundary(spec, search=args.search, tol=args.tol, progress=not args.quiet)
            save_dataset(ds, args.out / "boundary.nc")
            lines = [d for d in spec.axes if d != args.search]
            if len(lines) == 1:
                plot_boundary_map(ds, path=args.out / "boundary_map.png")
            else:  # an earlier run's map would sit beside this boundary
                (args.out / "boundary_map.png").unlink(missing_ok=True)
        used, grid = ds.attrs["n_simulations"], ds.attrs["grid_equivalent_simulations"]
        print(
            f"{used} simulations instead of {grid} for a grid of spacing {args.tol:g} "
            f"({grid / used:.1f}x fewer); wrote {args.out / 'boundary.nc'} "
            f"({time.perf_counter() - start:.1f} s)"
        )
        return ds

    return _computing(compute, lambda _: None)


def _load_sweep(path: Path) -> tuple[Any, Any]:
    """A sweep dataset and its spec, or one `UsageError` line saying why it is not one."""
    from jaxchair.sim._metrics import METRIC_NAMES
    from jaxchair.studies.sweep import load_dataset, spec_of

    try:
        ds = load_dataset(path)
    except ValueError:
        raise
    except Exception as exc:  # noqa: BLE001 - netCDF4/HDF5/xarray raise many kinds
        raise UsageError(f"{str(path)!r} is not a readable NetCDF file: {_one_line(exc)}") from None
    if ds.attrs.get("title") != "jaxchair sweep" or "spec" not in ds.attrs:
        raise UsageError(f"{str(path)!r} is not a jaxchair sweep dataset (no sweep spec in it)")
    try:
        spec = spec_of(ds)
    except (ValueError, RecursionError) as exc:
        raise UsageError(f"{str(path)!r}: its stored sweep spec is invalid: {exc}") from None
    missing = [m for m in METRIC_NAMES if m not in ds.data_vars]
    missing += [a for a in (*spec.axes, "controller") if a not in ds.coords]
    if missing:
        raise UsageError(f"{str(path)!r} lacks {', '.join(missing[:4])}: not a complete sweep")
    return ds, spec


def cmd_plot(args: argparse.Namespace) -> int:
    from jaxchair.plotting import sweep_summary_lines, write_sweep_figures

    ds, spec = _load_sweep(args.folder)
    _check_map_axes(args, spec)
    out = args.out or (args.folder if args.folder.is_dir() else args.folder.parent)
    _check_writable_target(out, "--out", folder=True)

    def finish(paths: list[Path]) -> None:
        for line in sweep_summary_lines(ds):
            print(line)
        print(f"wrote {', '.join(p.name for p in paths)} in {out}/")

    return _computing(lambda: write_sweep_figures(ds, out, args.x, args.y), finish)


def cmd_bench(args: argparse.Namespace) -> int:
    use_cpu_cores(args.host_devices)
    _check_writable_target(args.out, "--out")

    def compute():
        from jaxchair.bench._run import run_bench

        return run_bench(quick=args.quick, log=lambda msg: print(msg, file=sys.stderr, flush=True))

    def finish(result) -> None:
        from jaxchair.bench._run import format_table

        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2, allow_nan=False) + "\n", encoding="utf-8")
        print(format_table(result))
        print(f"\nwrote {args.out}")

    return _computing(compute, finish)


def _computing(
    compute: Callable[[], Any], finish: Callable[[Any], None], partial: str | None = None
) -> int:
    """Run the compute stage, then `finish` (report, write). Input has been validated, so an
    error here is a failure of the run: exit 1 with one line (`partial`: where the work
    finished so far is kept)."""
    try:
        result = compute()
    except KeyboardInterrupt:
        kept = f"; {partial}" if partial else ""
        print(f"jaxchair: interrupted{kept}", file=sys.stderr)
        return 130
    except (UsageError, InputError):
        raise  # bad input found only now (before anything was written): exit 2 all the same
    except Exception as exc:  # noqa: BLE001 - every failure becomes one line (or --debug)
        return _failed("the run failed", exc, partial)
    try:
        finish(result)
    except Exception as exc:  # noqa: BLE001
        return _failed("writing the results failed", exc, partial)
    return 0


def _failed(what: str, exc: BaseException, partial: str | None) -> int:
    if _debug():
        traceback.print_exception(exc)
    kept = f"; {partial}" if partial else ""
    print(f"jaxchair: {what}: {_one_line(exc)}{kept}", file=sys.stderr)
    return 1


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    if isinstance(exc, (ValueError, UsageError)):
        return text
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _debug() -> bool:
    return bool(_DEBUG or os.environ.get("JAXCHAIR_DEBUG"))


_DEBUG = False


_NEGATIVE_VALUE = re.compile(r"^-(\d|\.\d)")


def attach_negative_values(argv: Sequence[str]) -> list[str]:
    """`--theta-b0 -0.6:0.6:121` -> `--theta-b0=-0.6:0.6:121`.

    argparse takes a token starting with "-" for an option unless it is a plain negative
    number; a range is not. No jaxchair option starts with a digit, so a token like "-0.6…"
    after an option without "=" is always that option's value.
    """
    out: list[str] = []
    for token in argv:
        if out and _NEGATIVE_VALUE.match(token) and out[-1].startswith("--") and "=" not in out[-1]:
            out[-1] = f"{out[-1]}={token}"
        else:
            out.append(token)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `jaxchair` console script.

    Exit status: 0 done; 2 bad input (one line, before any compute); 1 a failure during
    the run (one line saying what failed and where finished work is kept); 130
    interrupted. `--debug` (or `JAXCHAIR_DEBUG=1`) adds the traceback.
    """
    global _DEBUG
    parser = build_parser()
    try:
        argv = attach_negative_values(sys.argv[1:] if argv is None else argv)
        args = parser.parse_args(argv)
        _DEBUG = args.debug
        import jax
        import matplotlib

        matplotlib.use("Agg")  # a command draws into files, never onto a screen

        use_wide_vectors()
        jax.config.update("jax_enable_x64", True)  # entry points choose float64 unless asked
        # (config only: the backend, and with it XLA_FLAGS, starts at the first computation)
        enable_compilation_cache()
        return args.func(args)
    except (UsageError, ValueError) as exc:
        if _debug():
            traceback.print_exception(exc)
        print(f"jaxchair: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("jaxchair: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 - a bug, but still one line unless --debug
        return _failed("internal error (rerun with --debug for the traceback)", exc, None)
    finally:
        _DEBUG = False


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
