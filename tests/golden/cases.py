"""Golden outputs: the numbers the command line gives today, to be kept bit for bit.

Each case is a `jaxchair` command line (the stable interface, so the same cases run on
any version of the code) and a reader that turns what it wrote into named arrays. The
stored goldens were recorded with `python tests/golden/record.py` at the commit named in
`tests/golden/goldens.json`; `tests/test_golden.py` runs the same cases and compares.

A case: `simulate --json` for every controller, realism options off and on; a small sweep
per controller, realism off and on; one tune step's gains; `reproduce`'s summary.json.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

CONTROLLERS = ("hsmc", "qsmc", "lqr_cm", "lqr_pm")
REALISM = [
    "--tau-w-max", "150", "--motor-lag", "0.01", "--noise", "theta_b=0.001",
    "--delay-periods", "1", "--control-every", "2",
]  # fmt: skip
SWEEP = ["--theta-b0", "-0.4:0.4:5", "--delta-m-b", "-20:30:3", "--T", "3", "--quiet"]
# Two host devices everywhere: the device layout changes bits (docs/sweeps.md, "The engine").
SWEEP_DEVICES = ["--host-devices", "2"]


def _flatten(prefix: str, value: Any, out: dict[str, np.ndarray]) -> None:
    """Nested JSON -> flat `prefix/key` arrays (None, NaN in JSON, becomes NaN)."""
    if isinstance(value, dict):
        for key, item in value.items():
            _flatten(f"{prefix}/{key}", item, out)
    elif isinstance(value, list) and all(isinstance(v, (int, float, type(None))) for v in value):
        out[prefix] = np.asarray([np.nan if v is None else v for v in value], dtype=float)
    elif isinstance(value, (bool, int, float)) or value is None:
        out[prefix] = np.asarray(np.nan if value is None else value, dtype=float)
    # strings (names, paths, timestamps) are not numbers to keep


def _read_json(path: Path, prefix: str) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    _flatten(prefix, json.loads(path.read_text()), out)
    return out


def _read_sweep(path: Path, prefix: str) -> dict[str, np.ndarray]:
    import xarray as xr

    with xr.open_dataset(path, engine="netcdf4") as ds:
        out = {}
        for name in sorted(ds.data_vars):
            values = ds[name].values
            out[f"{prefix}/{name}"] = np.asarray(values, dtype=float)
        return out


def cases() -> list[tuple[str, list[str], Callable[[Path], dict[str, np.ndarray]]]]:
    """(name, argv writing into the current folder, reader of what it wrote)."""
    out: list[tuple[str, list[str], Callable[[Path], dict[str, np.ndarray]]]] = []
    for controller in CONTROLLERS:
        for realism, flags in (("ideal", []), ("realism", REALISM)):
            name = f"simulate-{controller}-{realism}"
            argv = ["simulate", "--controller", controller, "--T", "5", *flags]
            out.append(
                (name, [*argv, "--json", "m.json"], lambda d, n=name: _read_json(d / "m.json", n))
            )
    for realism, flags in (("ideal", []), ("realism", REALISM)):
        name = f"sweep-{realism}"
        argv = ["sweep", "--controllers", ",".join(CONTROLLERS), *SWEEP, *SWEEP_DEVICES, *flags]
        out.append(
            (name, [*argv, "--out", "s"], lambda d, n=name: _read_sweep(d / "s" / "sweep.nc", n))
        )
    tune = [
        "tune", "--controller", "qsmc", "--steps", "1", "--batch", "4", "--validation", "4",
        "--eval-every", "1", "--baseline", "none", "--heldout", "none", "--T", "1", "--quiet",
        "--host-devices", "1",
    ]  # fmt: skip
    out.append(
        (
            "tune-step",
            [*tune, "--out", "t"],
            lambda d: _read_json(d / "t" / "gains.json", "tune-step"),
        )
    )
    reproduce = ["reproduce", "--T", "5", "--out", "r"]
    out.append(
        ("reproduce", reproduce, lambda d: _read_json(d / "r" / "summary.json", "reproduce"))
    )
    return out


def produce(python: str, folder: Path, only: list[str] | None = None) -> dict[str, np.ndarray]:
    """Run every case with `python -m jaxchair` in its own subfolder of `folder`."""
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "JAXCHAIR_NO_CACHE": "1"}
    env.pop("XLA_FLAGS", None)
    arrays: dict[str, np.ndarray] = {}
    for name, argv, read in cases():
        if only is not None and name not in only:
            continue
        where = folder / name
        where.mkdir(parents=True)
        proc = subprocess.run(
            [python, "-m", "jaxchair", *argv], cwd=where, env=env, capture_output=True, text=True
        )
        if proc.returncode != 0:
            raise RuntimeError(
                f"golden case {name} failed ({proc.returncode}): {proc.stderr[-2000:]}"
            )
        arrays.update(read(where))
    return arrays


def machine() -> str:
    """The CPU the goldens were recorded on: bits are only promised on the same kind."""
    model = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
        flags = next(
            line
            for line in Path("/proc/cpuinfo").read_text().splitlines()
            if line.startswith("flags")
        )
        model += " avx512f" if " avx512f" in flags else ""
    except (OSError, StopIteration):
        pass
    return f"{platform.machine()} {model}"
