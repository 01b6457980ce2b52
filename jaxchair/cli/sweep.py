"""`jaxchair sweep`: a grid or Monte Carlo sweep into a durable folder (NetCDF, maps).

`add_spec_options` and `build_sweep_spec` also serve `boundary`, which takes a sweep's
flags: every numeric input may be a grid axis START:STOP:COUNT or one value.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from jaxchair.cli import _app, _options
from jaxchair.cli._app import UsageError
from jaxchair.cli._types import (
    Axis,
    Grammar,
    finite_float,
    nonnegative_int,
    pair_type,
    positive_int,
)
from jaxchair.plotting import default_map_axes, sweep_summary_lines, write_sweep_figures

DEFAULT_SWEEP_DIR = Path("jaxchair-results") / "sweep"


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "sweep",
        help="Monte Carlo / grid sweep: labelled dataset (NetCDF), stability and power maps",
        description="Sweep scenario inputs, plant parameters, realism magnitudes or gains for "
        "one or more controllers. A value START:STOP:COUNT makes a grid axis, a single value "
        "a fixed input.",
    )
    add_spec_options(p)
    _options.add_folder_options(p, DEFAULT_SWEEP_DIR, resume=True)
    _options.add_map_axes(p)
    p.add_argument(
        "--coordinator", metavar="HOST:PORT", help="multi-process run: jax.distributed coordinator"
    )
    p.add_argument(
        "--num-processes",
        type=positive_int,
        metavar="N",
        help="multi-process run: number of processes",
    )
    p.add_argument(
        "--process-id",
        type=nonnegative_int,
        metavar="I",
        help="multi-process run: this process's index",
    )
    p.set_defaults(run=run)


def add_spec_options(p: argparse.ArgumentParser) -> None:
    """The flags that define a sweep's spec (shared by `sweep` and `boundary`)."""
    p.add_argument(
        "--spec", type=Path, metavar="FILE.toml", help="sweep spec file; flags below override it"
    )
    _options.add_controllers(p)
    _options.add_scenario_options(p, Grammar.AXIS)
    _options.add_plant_options(p, Grammar.AXIS)
    _options.add_realism_options(p, Grammar.AXIS)
    _options.add_gains_options(p, Grammar.AXIS)
    p.add_argument(
        "--axis",
        type=pair_type(Grammar.AXIS),
        action="append",
        default=[],
        metavar="NAME=START:STOP:COUNT|VALUE",
        help="any input by its spec name: scenario input, plant parameter (plant only), "
        "realism magnitude or gain (repeatable)",
    )
    p.add_argument(
        "--random",
        type=_random_axis,
        action="append",
        default=[],
        metavar="NAME=DIST:A:B",
        help="random axis: uniform:LOW:HIGH, lhs:LOW:HIGH or normal:MEAN:STD (repeatable)",
    )
    p.add_argument("--samples", type=positive_int, metavar="N", help="number of random samples")
    _options.add_seed(p)
    _options.add_config_options(p, auto_precision=True)
    _options.add_chunking(p)


def _random_axis(text: str) -> dict[str, Any]:
    name, sep, value = text.partition("=")
    parts = value.split(":")
    if not sep or not name.strip() or len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected NAME=DIST:A:B, got {text!r}")
    a, b = finite_float(parts[1]), finite_float(parts[2])
    return {"name": name.strip(), "distribution": parts[0], "a": a, "b": b}


SPEC_SETTINGS = (
    "samples",
    "seed",
    "chunk_size",
    "memory_budget_mb",
    "stop_at",
)


def build_sweep_spec(args: argparse.Namespace) -> Any:
    """The `SweepSpec` of `jaxchair sweep`: a TOML file, if given, overridden by flags."""
    from jaxchair.sim import REALISM_FIELDS
    from jaxchair.studies.spec import SweepSpec, read_spec_toml, upgrade_layout

    # The file in today's layout ([config], [realism] tables), so flags merge into them.
    d = upgrade_layout(dict(read_spec_toml(args.spec) if args.spec else {}))
    grid, fixed = _design(args)
    if grid or args.random:  # axes given as flags replace the file's design
        d["grid"], d["random"] = grid, args.random
        d.setdefault("samples", 0)
    realism = {k: v for k, v in fixed.items() if k in REALISM_FIELDS}
    realism.update(
        {
            k: getattr(args, k)
            for k in ("noise_seed", "motor_reaction")
            if getattr(args, k, None) is not None
        }
    )
    fixed = {k: v for k, v in fixed.items() if k not in REALISM_FIELDS}
    if fixed:
        d["fixed"] = {**d.get("fixed", {}), **fixed}
    if realism:
        d["realism"] = {**d.get("realism", {}), **realism}
    if args.param:
        d["params"] = {**d.get("params", {}), **_options.nominal_values(args)}
    if args.controllers is not None:
        d["controllers"] = tuple(c.strip() for c in args.controllers.split(",") if c.strip())
    if args.gains:
        from jaxchair.io import gains_to_dict

        gains = _options.load_gains_files(args.gains)
        d["gains"] = {**d.get("gains", {}), **{c: gains_to_dict(g) for c, g in gains.items()}}
    config = _options.config_values(args)
    if "precision" in config:  # the sweep's, not a SimConfig field
        d["precision"] = config.pop("precision")
    if config:
        d["config"] = {**d.get("config", {}), **config}
    d.update({k: getattr(args, k) for k in SPEC_SETTINGS if getattr(args, k) is not None})
    if not (d.get("grid") or d.get("random")):
        raise UsageError(
            "no axis to sweep: give e.g. --theta-b0 -0.6:0.6:121 or "
            "--random theta_b0=uniform:-0.6:0.6 --samples 1000"
        )
    spec = SweepSpec.from_dict(d)
    from jaxchair.studies.engine import check_results_memory

    check_results_memory(spec)  # from the counts, before a point is drawn or a folder made
    return spec


def _design(args: argparse.Namespace) -> tuple[list[dict[str, Any]], dict[str, float]]:
    """Grid axes (START:STOP:COUNT) and fixed inputs (one value), in the order of the
    flags' groups: scenario inputs, realism, plant, gains, then `--axis`."""
    named = [
        *_options.scenario_values(args).items(),
        *_options.realism_values(args).items(),
        *args.plant,
        *args.gain,
        *args.axis,
    ]
    _options.once("the sweep's flags", named)  # a name once, whichever flag gave it
    grid = [value.as_dict(name) for name, value in named if isinstance(value, Axis)]
    fixed = {name: value for name, value in named if not isinstance(value, Axis)}
    return grid, fixed


def check_map_axes(args: argparse.Namespace, spec: Any) -> None:
    """`--x` and `--y` name swept axes, and two different ones."""
    for flag in ("x", "y"):
        name = getattr(args, flag)
        if name is not None and name not in spec.axes:
            raise UsageError(f"--{flag} {name!r} is not a swept axis; axes: {', '.join(spec.axes)}")
    x, y = default_map_axes(spec.axes, args.x, args.y)
    if x == y:
        raise UsageError(f"--x and --y are both {x!r}: a map needs two different axes")


def _check_distributed(args: argparse.Namespace) -> None:
    distributed = (args.coordinator, args.num_processes, args.process_id)
    if any(v is not None for v in distributed) and not all(v is not None for v in distributed):
        raise UsageError(
            "a multi-process run needs --coordinator, --num-processes and --process-id"
        )
    if args.process_id is not None and not 0 <= args.process_id < args.num_processes:
        raise UsageError(
            f"--process-id must be in [0, {args.num_processes}), got {args.process_id}"
        )


def run(args: argparse.Namespace) -> int:
    from jaxchair.runtime import use_cpu_cores
    from jaxchair.studies.sweep import prepare_folder_check

    spec = build_sweep_spec(args)
    check_map_axes(args, spec)
    if args.resume and args.overwrite:
        raise UsageError("--resume and --overwrite exclude each other")
    _check_distributed(args)
    _app.check_writable(args.out, "--out", folder=True)
    prepare_folder_check(args.out, spec, resume=args.resume, overwrite=args.overwrite)
    use_cpu_cores(args.host_devices)
    return _app.run_stage(
        lambda: _compute(args, spec),
        lambda _: None,
        partial=f"finished chunks are kept in {args.out}/ (finish with --resume)",
    )


def _compute(args: argparse.Namespace, spec: Any) -> Any:
    from jaxchair.studies.sweep import run_sweep

    kwargs = _distributed(args)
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
        seconds = time.perf_counter() - start
        print(f"wrote {args.out / 'sweep.nc'} and maps in {args.out}/ ({seconds:.1f} s)")
    return ds


def _distributed(args: argparse.Namespace) -> dict[str, Any]:
    """`run_sweep`'s multi-process arguments (after `jax.distributed.initialize`), or none."""
    if args.coordinator is None:
        return {}
    import jax
    from jax.experimental import multihost_utils

    jax.distributed.initialize(
        coordinator_address=args.coordinator,
        num_processes=args.num_processes,
        process_id=args.process_id,
    )
    return {
        "process_index": jax.process_index(),
        "process_count": jax.process_count(),
        "barrier": multihost_utils.sync_global_devices,
    }
