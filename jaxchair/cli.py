"""The `jaxchair` command line.

Input is validated completely before any compute; bad input exits with status 2 and one
line on stderr (no traceback). Entry points compute in float64 unless asked otherwise.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

DEFAULT_REPRODUCE_DIR = Path("jaxchair-results") / "reproduce"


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


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1: {text!r}")
    return value


def name_value(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    return name.strip(), finite_float(value)


def _add_sim_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--T", type=finite_float, default=20.0, help="horizon in s (default 20)")
    p.add_argument("--dt", type=finite_float, default=1e-3, help="RK4 step in s (default 0.001)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="jaxchair", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    rep = sub.add_parser(
        "reproduce",
        help="re-run the paper's Section 5: figures, summary.json, report.md",
        description="Re-run the paper's Cases 1 and 2 (CM+HSMC vs PM+QSMC) and check its claims.",
    )
    rep.add_argument(
        "--out",
        type=Path,
        default=DEFAULT_REPRODUCE_DIR,
        help=f"output folder (default {DEFAULT_REPRODUCE_DIR})",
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
    sim.add_argument("--controller", help="hsmc or qsmc (default: the model's pairing; qsmc)")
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
        "--precision",
        choices=["float64", "float32"],
        default="float64",
        help="floating precision (default float64)",
    )
    sim.add_argument("--out", type=Path, metavar="FILE.npz", help="write the trajectory here")
    sim.add_argument(
        "--json", type=Path, metavar="FILE", help="write the metrics JSON here (default: stdout)"
    )
    sim.set_defaults(func=cmd_simulate)
    return parser


def _check_writable_target(path: Path, what: str) -> None:
    if path.exists() and path.is_dir():
        raise UsageError(f"{what} {str(path)!r} is a folder, expected a file")
    parent = path.parent if str(path.parent) else Path(".")
    if parent.exists() and not parent.is_dir():
        raise UsageError(f"{what} {str(path)!r}: {str(parent)!r} is not a folder")


def _load_gains_files(paths: Sequence[Path]) -> dict[str, Any]:
    from ._controllers import get_controller
    from ._io import load_gains

    out: dict[str, Any] = {}
    for path in paths:
        try:
            name = json.loads(path.read_text(encoding="utf-8")).get("controller")
        except FileNotFoundError:
            raise UsageError(f"gains file {str(path)!r} does not exist") from None
        except (OSError, json.JSONDecodeError, AttributeError) as exc:
            raise UsageError(f"gains file {str(path)!r} is not a gains JSON: {exc}") from None
        if not isinstance(name, str):
            raise UsageError(f"gains file {str(path)!r} names no controller")
        out[name] = load_gains(path, get_controller(name))
    return out


def cmd_reproduce(args: argparse.Namespace) -> int:
    from ._config import SimConfig
    from ._reproduce import reproduce

    SimConfig(T=args.T, dt=args.dt)  # validate before any compute
    gains = _load_gains_files(args.gains)
    cases = (1, 2) if args.case == "all" else (int(args.case),)
    if args.out.exists() and not args.out.is_dir():
        raise UsageError(f"--out {str(args.out)!r} exists and is not a folder")
    start = time.perf_counter()

    def log(msg: str) -> None:
        print(f"[{time.perf_counter() - start:6.1f} s] {msg}", file=sys.stderr, flush=True)

    return _computing(
        lambda: reproduce(args.out, cases=cases, T=args.T, dt=args.dt, gains=gains, log=log),
        lambda _: print(
            f"wrote {args.out / 'report.md'}, {args.out / 'summary.json'} and figures in {args.out}/"
        ),
    )


def cmd_simulate(args: argparse.Namespace) -> int:
    import jax.numpy as jnp

    from ._config import SimConfig
    from ._controllers import get_controller
    from ._io import load_gains, save_trajectory_npz, write_json
    from ._params import PARAM_NAMES, TABLE_2
    from ._runner import resolve_pairing, run_scenario
    from ._simulate import PAPER_CASES

    model, controller_name = resolve_pairing(args.model, args.controller)
    controller = get_controller(controller_name)
    inputs = dict(PAPER_CASES[args.case or 1])
    for key in ("theta_b0", "omega_d", "delta_m_b"):
        if getattr(args, key) is not None:
            inputs[key] = getattr(args, key)
    gains = load_gains(args.gains, controller) if args.gains else controller.default_gains
    if args.gain:
        from ._io import gains_to_dict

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
        theta_fall=args.theta_fall,
        theta_p_max=args.theta_p_max,
    )
    # The plant must be physical too: validate it before compiling anything.
    from ._params import perturbed

    perturbed(
        nominal, **{**plant_deltas, "m_b": plant_deltas.get("m_b", 0.0) + inputs["delta_m_b"]}
    )
    for target, what in ((args.out, "--out"), (args.json, "--json")):
        if target is not None:
            _check_writable_target(target, what)
    dtype = jnp.float64 if args.precision == "float64" else jnp.float32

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
        )

    def report(result) -> None:
        from ._io import gains_to_dict, to_jsonable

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
                "theta_fall": config.theta_fall,
                "theta_p_max": config.theta_p_max,
                "motor_reaction": args.motor_reaction,
                "precision": args.precision,
            },
            "metrics": result.metrics,
        }
        if args.out is not None:
            save_trajectory_npz(
                args.out,
                result.trajectory,
                result.final_state,
                {"model": model, "controller": controller_name},
            )
            print(f"wrote trajectory {args.out}", file=sys.stderr)
        if args.json is not None:
            write_json(args.json, doc)
            print(f"wrote metrics {args.json}", file=sys.stderr)
        else:
            print(json.dumps(to_jsonable(doc), indent=2, allow_nan=False))

    return _computing(compute, report)


def _computing(compute, finish) -> int:
    """Run the compute stage; input has been validated, so errors here are real failures."""
    try:
        result = compute()
    except KeyboardInterrupt:
        print("jaxchair: interrupted", file=sys.stderr)
        return 130
    finish(result)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `jaxchair` console script."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        import jax

        jax.config.update("jax_enable_x64", True)  # entry points choose float64 unless asked
        return args.func(args)
    except (UsageError, ValueError) as exc:
        message = " ".join(str(exc).split())
        print(f"jaxchair: error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
