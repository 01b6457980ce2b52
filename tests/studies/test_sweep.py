"""Sweeps: the engine against single runs, designs, devices, processes, durability, maps."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import xarray as xr

import jaxchair as jc
from jaxchair.cli import main
from jaxchair.runtime import VECTOR_WIDTH_FLAG, use_wide_vectors
from jaxchair.studies.runner import run_scenario

# The tests that compute a sweep or run subprocesses are `slow`; the designs' sampling and
# the refusals before compute run in the quick loop.

SMALL = jc.SweepSpec(
    controllers=("hsmc", "qsmc"),
    grid=(jc.GridAxis("theta_b0", -0.3, 0.3, 3), jc.GridAxis("delta_m_b", -20.0, 20.0, 3)),
    fixed={"omega_d": 10.0},
    config=jc.SimConfig(T=0.5),
)
CLI_GRID = ["--theta-b0", "-0.3:0.3:3", "--delta-m-b", "-20:20:2", "--omega-d", "10", "--T", "0.3"]


def env_with(**extra: str) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(Path(__file__).parents[2]), env.get("PYTHONPATH", "")])
    env.update(extra)
    return env


def kill_when(argv: list[str], ready: Callable[[], bool]) -> None:
    """Start `jaxchair *argv` in a subprocess and SIGKILL it as soon as `ready()` (or
    after 240 s)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "jaxchair", *argv],
        env=env_with(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and not ready():
        time.sleep(0.002)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()


def kill_mid_run(argv: list[str], chunks: Path, at_least: int = 3) -> int:
    """Start `jaxchair *argv` in a subprocess, SIGKILL it once `chunks` holds `at_least`
    finished chunk files (or after 240 s), and return how many it had finished."""
    kill_when(argv, lambda: len(list(chunks.glob("*.npz"))) >= at_least)
    return len(list(chunks.glob("*.npz")))


def cli(*argv: str, **env: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "jaxchair", *argv],
        capture_output=True,
        text=True,
        timeout=300,
        env=env_with(**env),
    )


def assert_same_dataset(a: xr.Dataset, b: xr.Dataset) -> None:
    assert list(a.data_vars) == list(b.data_vars)
    for name in a.data_vars:
        np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)
    for name in a.coords:
        np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)


@pytest.fixture(scope="module")
def small_ds() -> xr.Dataset:
    return jc.run_sweep(SMALL, progress=False)


@pytest.mark.slow
def test_dataset_is_labelled_with_spec_names(small_ds):
    assert small_ds["balanced"].dims == ("controller", "theta_b0", "delta_m_b")
    assert list(small_ds["controller"].values) == ["hsmc", "qsmc"]
    np.testing.assert_allclose(small_ds["theta_b0"], [-0.3, 0.0, 0.3])
    assert small_ds["delta_m_b"].attrs["units"] == "kg"
    assert set(small_ds.data_vars) == set(jc.sim.METRIC_NAMES)
    assert jc.studies.sweep.spec_of(small_ds) == SMALL
    for key in ("jaxchair_version", "jax_version", "compute_seconds", "created"):
        assert key in small_ds.attrs


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["hsmc", "qsmc"])
@pytest.mark.parametrize(("theta_b0", "delta_m_b"), [(-0.3, -20.0), (0.0, 20.0), (0.3, 0.0)])
def test_sweep_point_equals_single_simulate(small_ds, controller, theta_b0, delta_m_b):
    single = run_scenario(
        controller=controller,
        theta_b0=theta_b0,
        omega_d=10.0,
        delta_m_b=delta_m_b,
        config=SMALL.config,
        record=False,
    )
    point = small_ds.sel(controller=controller, theta_b0=theta_b0, delta_m_b=delta_m_b)
    for name in jc.sim.METRIC_NAMES:
        np.testing.assert_allclose(
            point[name].values, single.metrics[name], rtol=1e-12, atol=0, err_msg=name
        )


def test_random_designs_are_reproducible_and_well_formed():
    axes = (
        jc.RandomAxis("theta_b0", "uniform", -0.5, 0.5),
        jc.RandomAxis("delta_m_b", "normal", 0.0, 10.0),
        jc.RandomAxis("omega_d", "lhs", 0.0, 20.0),
    )
    spec = jc.SweepSpec(
        controllers=("qsmc",), random=axes, samples=400, seed=7, config=jc.SimConfig(T=0.1)
    )
    a, b = jc.studies.sweep.sample_points(spec), jc.studies.sweep.sample_points(spec)
    other = jc.studies.sweep.sample_points(
        jc.SweepSpec(
            controllers=("qsmc",), random=axes, samples=400, seed=8, config=jc.SimConfig(T=0.1)
        )
    )
    for name in a:
        np.testing.assert_array_equal(a[name], b[name])
        assert not np.allclose(a[name], other[name])
    assert a["theta_b0"].min() >= -0.5 and a["theta_b0"].max() <= 0.5
    assert abs(a["delta_m_b"].std() - 10.0) < 1.5
    # Latin hypercube: exactly one sample in each of the 400 strata.
    strata = np.floor(a["omega_d"] / 20.0 * 400).astype(int)
    assert sorted(strata) == list(range(400))


@pytest.mark.slow
def test_random_sweep_dataset_has_sample_dimension():
    spec = jc.SweepSpec(
        controllers=("hsmc",),
        random=(jc.RandomAxis("theta_b0", "uniform", -0.2, 0.2),),
        samples=6,
        seed=1,
        config=jc.SimConfig(T=0.2),
    )
    ds = jc.run_sweep(spec, progress=False)
    assert ds["fell"].dims == ("controller", "sample")
    np.testing.assert_array_equal(
        ds["theta_b0"].values, jc.studies.sweep.sample_points(spec)["theta_b0"]
    )
    first = run_scenario(
        controller="hsmc", theta_b0=float(ds["theta_b0"][0]), config=spec.config, record=False
    )
    assert float(ds["peak_abs_tau_w"][0, 0]) == pytest.approx(
        first.metrics["peak_abs_tau_w"], rel=1e-12
    )


@pytest.mark.slow
def test_gain_and_plant_parameter_axes():
    spec = jc.SweepSpec(
        controllers=("qsmc",),
        grid=(jc.GridAxis("rho1", 0.1, 0.4, 2), jc.GridAxis("l", 0.25, 0.35, 2)),
        config=jc.SimConfig(T=0.3),
    )
    ds = jc.run_sweep(spec, progress=False)
    # A plant parameter axis changes the plant only; the controller keeps Table 2.
    plant = jc.TABLE_2.replace(l=0.35)
    model, controller = jc.pendulum(), jc.qsmc()
    scenario = jc.make_scenario(model, theta_b0=0.2, omega_d=20.0)
    scenario = jc.Scenario(scenario.initial, plant, jc.TABLE_2, scenario.reference)
    single = jc.simulate(
        model, controller, scenario, jc.QSMCGains(rho1=0.4), config=spec.config, record=False
    )
    got = ds.sel(controller="qsmc", rho1=0.4, l=0.35)
    assert float(got["peak_abs_tau_w"]) == pytest.approx(
        float(single.metrics.peak_abs_tau_w), rel=1e-12
    )
    assert float(ds["peak_abs_tau_w"].sel(controller="qsmc", rho1=0.1, l=0.25)) != float(
        got["peak_abs_tau_w"]
    )


@pytest.mark.slow
def test_diverging_scenario_is_marked_and_isolated():
    spec = jc.SweepSpec(
        controllers=("qsmc",),
        grid=(jc.GridAxis("rho1", 0.2, 1e200, 2),),
        chunk_size=2,
        config=jc.SimConfig(T=0.2),
    )
    ds = jc.run_sweep(spec, progress=False).sel(controller="qsmc")
    bad, good = ds.sel(rho1=1e200), ds.sel(rho1=0.2)
    assert bool(bad["fell"]) and bool(bad["diverged"])
    for name in jc.sim.METRIC_NAMES:
        if name not in ("t_fall", "min_abs_det"):
            assert np.isfinite(float(bad[name])), name
            assert np.isfinite(float(good[name])), name
    single = run_scenario(
        controller="qsmc", gains=jc.QSMCGains(rho1=0.2), config=spec.config, record=False
    )
    for name in jc.sim.METRIC_NAMES:
        np.testing.assert_allclose(
            float(good[name]), single.metrics[name], rtol=1e-12, err_msg=name
        )


BAD_SPECS = [
    (lambda: {"grid": (jc.GridAxis("theta_b0", 0, 1, 0),)}, "count: must be an integer in"),
    (lambda: {"grid": (jc.GridAxis("height", 0, 1, 3),)}, "unknown axis 'height'"),
    (lambda: {"grid": (jc.GridAxis("theta_b0", 1, 0, 3),)}, "stop 0.0 < start 1.0"),
    (lambda: {"grid": (jc.GridAxis("rho1", 0, 1, 3),)}, "a gain of only some"),
    (
        lambda: {"grid": (jc.GridAxis("theta_b0", 0, 1, 3),), "params": {"mass": 1}},
        "unknown physical parameter",
    ),
    (
        lambda: {"grid": (jc.GridAxis("theta_b0", 0, 1, 3),), "fixed": {"theta_b0": 0.1}},
        "both swept and fixed",
    ),
    (
        lambda: {"grid": (jc.GridAxis("theta_b0", 0, 1, 3),), "controllers": ("pid",)},
        "unknown controller",
    ),
    (lambda: {}, "no axis to sweep"),
    (
        lambda: {"random": (jc.RandomAxis("theta_b0", "cauchy", 0, 1),), "samples": 3},
        "distribution: must be one of",
    ),
    (
        lambda: {"random": (jc.RandomAxis("theta_b0", "uniform", 0, 1),), "samples": 0},
        "samples must be",
    ),
    (
        lambda: {
            "grid": (jc.GridAxis("theta_b0", 0, 1, 3),),
            "config": jc.SimConfig(T=0.0105, dt=0.001),
        },
        "whole number of dt",
    ),
]


@pytest.mark.parametrize(("kwargs", "needle"), BAD_SPECS)
def test_bad_spec_refused_before_compute(kwargs, needle):
    with pytest.raises(ValueError, match=needle.replace("(", r"\(")):
        jc.SweepSpec(**kwargs())


def test_swept_values_out_of_range_refused():
    spec = jc.SweepSpec(
        controllers=("hsmc",),
        grid=(jc.GridAxis("delta_m_b", -60.0, 0.0, 3),),
        config=jc.SimConfig(T=0.1),
    )
    with pytest.raises(ValueError, match="PhysicalParams.m_b"):
        jc.run_sweep(spec, progress=False)


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--theta-b0", "-0.3:0.3:0"], "count: must be"),
        (["--theta-b0", "0.3:-0.3:3"], "stop -0.3 < start 0.3"),
        (["--axis", "zeta=0:1:3"], "unknown axis 'zeta'"),
        (["--theta-b0", "0:1"], "START:STOP:COUNT"),
        (["--omega-d", "10"], "no axis to sweep"),
        (["--theta-b0", "0:1:3", "--param", "m_b=-1"], "PhysicalParams.m_b"),
        (["--theta-b0", "0:1:3", "--resume", "--overwrite"], "exclude each other"),
        (["--theta-b0", "0:1:3", "--x", "omega_d"], "not a swept axis"),
        (["--random", "theta_b0=uniform:0"], "NAME=DIST:A:B"),
    ],
)
def test_sweep_cli_bad_input(capsys, tmp_path, argv, needle):
    code = main(["sweep", "--out", str(tmp_path / "out"), *argv])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and needle in err
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_cli_sweep_folder_rules_and_plot(capsys, tmp_path):
    out = tmp_path / "sweep"
    argv = ["sweep", *CLI_GRID, "--controllers", "hsmc", "--out", str(out), "--quiet"]
    assert main(argv) == 0
    for name in (
        "sweep.nc",
        "run.json",
        "stability_map.png",
        "map_energy_w.png",
        "map_max_abs_theta_p.png",
        "summary.txt",
    ):
        assert (out / name).exists(), name
    assert "hsmc: balanced" in capsys.readouterr().out
    # The same folder: refused without --resume; a different spec refused without --overwrite.
    assert main(argv) == 2
    assert "already holds this sweep" in capsys.readouterr().err
    assert main([*argv[:-1], "--T", "0.2", "--quiet"]) == 2
    assert "holds a different sweep" in capsys.readouterr().err
    assert main([*argv, "--resume"]) == 0
    capsys.readouterr()
    # Loading needs only xarray; plot redraws from the dataset without recomputing it.
    ds = xr.open_dataset(out / "sweep.nc")
    assert json.loads(ds.attrs["spec"])["config"]["T"] == 0.3
    ds.close()
    stamp = (out / "sweep.nc").stat().st_mtime_ns
    (out / "stability_map.png").unlink()
    assert main(["plot", str(out)]) == 0
    assert (out / "stability_map.png").exists() and (out / "sweep.nc").stat().st_mtime_ns == stamp
    assert main([*argv[:-1], "--T", "0.2", "--quiet", "--overwrite"]) == 0
    assert json.loads((out / "run.json").read_text())["spec"]["config"]["T"] == 0.2


@pytest.mark.slow
def test_toml_spec(tmp_path):
    path = tmp_path / "spec.toml"
    path.write_text(
        'controllers = ["qsmc"]\nT = 0.5\nprecision = "float32"\n'
        "[grid]\ntheta_b0 = [-0.6, 0.6, 121]\ndelta_m_b = [-30, 40, 71]\n"
        "[fixed]\nomega_d = 10.0\n[gains.qsmc]\nrho1 = 0.3\n"
    )
    spec = jc.studies.spec.load_spec_toml(path)
    assert (
        spec.controllers == ("qsmc",) and spec.n_points == 121 * 71 and spec.precision == "float32"
    )
    assert spec.grid[1] == jc.GridAxis("delta_m_b", -30, 40, 71)
    assert spec.gains == {"qsmc": {"rho1": 0.3}} and spec.fixed == {"omega_d": 10.0}
    path.write_text("[grid]\ntheta_b0 = [0, 1]\n")
    with pytest.raises(ValueError, match=r"grid.theta_b0 must be \[start, stop, count\]"):
        jc.studies.spec.load_spec_toml(path)


def assert_same_results(a: xr.Dataset, b: xr.Dataset) -> None:
    """Identical verdicts; numbers equal to 1e-12 (XLA compiles other vector code for another
    device count or batch shape, which can move the last bit)."""
    for name in jc.sim.METRIC_NAMES:
        if a[name].dtype == bool:
            np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)
        else:
            np.testing.assert_allclose(
                a[name].values, b[name].values, rtol=1e-12, atol=1e-300, err_msg=name
            )


@pytest.mark.slow
def test_two_host_devices_give_the_same_results(tmp_path):
    base = ["sweep", *CLI_GRID, "--quiet", "--chunk-size", "4"]
    one = cli(*base, "--out", str(tmp_path / "a"), "--host-devices", "1")
    two = cli(
        *base, "--out", str(tmp_path / "b"), XLA_FLAGS="--xla_force_host_platform_device_count=2"
    )
    default = cli(*base, "--out", str(tmp_path / "c"))  # a sweep uses every core by default
    for r in (one, two, default):
        assert r.returncode == 0, r.stderr
    a, b = jc.load_dataset(tmp_path / "a"), jc.load_dataset(tmp_path / "b")
    assert a.attrs["devices"] == "1 x cpu" and b.attrs["devices"] == "2 x cpu"
    assert jc.load_dataset(tmp_path / "c").attrs["devices"] == f"{os.cpu_count()} x cpu"
    assert_same_results(a, b)


@pytest.mark.slow
@pytest.mark.parametrize("precision", ["float64", "float32"])
def test_wide_vectors_change_no_bit(tmp_path, precision):
    """The CLI prefers 512-bit vectors (`use_wide_vectors`); a sweep compiled for 256-bit
    vectors gives bitwise the same dataset."""
    base = ["sweep", *CLI_GRID, "--quiet", "--precision", precision, "--T", "2"]
    wide = cli(*base, "--out", str(tmp_path / "wide"))
    narrow = cli(*base, "--out", str(tmp_path / "narrow"), XLA_FLAGS=f"{VECTOR_WIDTH_FLAG}=256")
    for r in (wide, narrow):
        assert r.returncode == 0, r.stderr
    a, b = jc.load_dataset(tmp_path / "wide"), jc.load_dataset(tmp_path / "narrow")
    assert a["fell"].values.any() and not a["fell"].values.all()  # both outcomes compared
    for name in jc.sim.METRIC_NAMES:
        np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)


def test_use_wide_vectors_keeps_a_chosen_width(monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
    use_wide_vectors()
    assert os.environ["XLA_FLAGS"].split() == [
        "--xla_force_host_platform_device_count=2",
        f"{VECTOR_WIDTH_FLAG}=512",
    ]
    use_wide_vectors()  # idempotent
    assert os.environ["XLA_FLAGS"].count(VECTOR_WIDTH_FLAG) == 1
    monkeypatch.setenv("XLA_FLAGS", f"{VECTOR_WIDTH_FLAG}=256")
    use_wide_vectors()
    assert os.environ["XLA_FLAGS"] == f"{VECTOR_WIDTH_FLAG}=256"


@pytest.mark.slow
def test_resume_after_kill_equals_uninterrupted(tmp_path):
    grid = [
        "--theta-b0",
        "-0.5:0.5:24",
        "--delta-m-b",
        "-10:10:2",
        "--T",
        "0.5",
        "--controllers",
        "qsmc",
    ]
    args = ["sweep", *grid, "--chunk-size", "2", "--quiet"]
    killed = tmp_path / "killed"
    done = kill_mid_run([*args, "--out", str(killed)], killed / "chunks")
    assert 3 <= done < 150, f"the kill must land mid-run ({done} of 150 chunks)"
    assert not (killed / "sweep.nc").exists()
    resumed = cli(*args, "--out", str(killed), "--resume")
    assert resumed.returncode == 0, resumed.stderr
    full = cli(*args, "--out", str(tmp_path / "full"))
    assert full.returncode == 0, full.stderr
    assert_same_dataset(jc.load_dataset(killed), jc.load_dataset(tmp_path / "full"))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_two_processes_with_jax_distributed_equal_one(tmp_path):
    shared, single = tmp_path / "shared", tmp_path / "single"
    base = ["sweep", *CLI_GRID, "--quiet", "--chunk-size", "2"]
    port = free_port()
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "jaxchair",
                *base,
                "--out",
                str(shared),
                "--coordinator",
                f"127.0.0.1:{port}",
                "--num-processes",
                "2",
                "--process-id",
                str(i),
            ],
            env=env_with(),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in range(2)
    ]
    outputs = [p.communicate(timeout=300) for p in procs]
    for p, (_, err) in zip(procs, outputs, strict=True):
        assert p.returncode == 0, err[-2000:]
    assert "hsmc: balanced" in outputs[0][0]  # process 0 reports and writes the result
    r = cli(*base, "--out", str(single))
    assert r.returncode == 0, r.stderr
    a, b = jc.load_dataset(shared), jc.load_dataset(single)
    assert "2 processes" in a.attrs["devices"]
    assert_same_dataset(a, b)  # one device per process, same chunks: bit for bit


@pytest.mark.slow
def test_cli_uses_a_persistent_compilation_cache(tmp_path):
    """Entry points keep compiled rollouts on disk (a repeated call loads them);
    JAXCHAIR_NO_CACHE turns that off. Speed itself is measured in BENCHMARKS.md, not here."""
    base = ["sweep", *CLI_GRID, "--controllers", "hsmc", "--quiet"]
    cache = tmp_path / "xla"
    first = cli(*base, "--out", str(tmp_path / "a"), JAXCHAIR_CACHE_DIR=str(cache))
    assert first.returncode == 0, first.stderr
    entries = sorted(p.name for p in cache.iterdir())
    assert entries, "the first run stores its compiled programs"
    again = cli(*base, "--out", str(tmp_path / "b"), JAXCHAIR_CACHE_DIR=str(cache))
    assert again.returncode == 0, again.stderr
    assert sorted(p.name for p in cache.iterdir()) == entries  # found, not compiled anew
    off = tmp_path / "off"
    r = cli(*base, "--out", str(tmp_path / "c"), JAXCHAIR_CACHE_DIR=str(off), JAXCHAIR_NO_CACHE="1")
    assert r.returncode == 0, r.stderr
    assert not off.exists()


@pytest.mark.slow
@pytest.mark.parametrize(
    "n, n_devices, blocks", [(16, 1, 4), (16, 2, 2), (24, 2, 3), (16, 1, 1), (12, 1, 1)]
)
def test_blocked_chunks_equal_one_batch_bit_for_bit(n, n_devices, blocks):
    # With n_devices > 1 the blocks' rows interleave the devices' slices (no sharding
    # here): each scenario's metrics must still come back in its own place.
    import jaxchair.studies.engine as sweep_mod

    spec = jc.SweepSpec(
        controllers=("qsmc",),
        grid=(jc.GridAxis("theta_b0", -0.5, 0.5, n),),
        fixed={"omega_d": 10.0, "delta_m_b": 5.0},
        config=jc.SimConfig(T=0.2),
    )
    fn = sweep_mod.batch_metrics_fn(spec, "qsmc")
    looped = sweep_mod.blocked(fn, n, n_devices, 4 if blocks > 1 else 64)
    assert (looped is fn) == (blocks == 1)
    points = {"theta_b0": jnp.linspace(-0.5, 0.5, n)}
    plain, split = jax.jit(fn)(points), jax.jit(looped)(points)
    for name in jc.sim.METRIC_NAMES:
        np.testing.assert_array_equal(
            np.asarray(getattr(split, name)), np.asarray(getattr(plain, name)), err_msg=name
        )


@pytest.mark.slow
def test_batched_riccati_solves_run_on_one_cpu_device():
    """LQR's prepare is batched only when its gains or ω_d are swept; then (and only then)
    the engine keeps it on one of several CPU host devices (the batched LAPACK solves have
    deadlocked XLA:CPU with two). Other controllers, and CPU-free layouts, keep them all."""
    from types import SimpleNamespace

    from jaxchair.studies.engine import Engine

    cpus = [SimpleNamespace(platform="cpu"), SimpleNamespace(platform="cpu")]
    gpus = [SimpleNamespace(platform="gpu"), SimpleNamespace(platform="gpu")]

    def spec(*axes, controllers=("lqr_cm", "hsmc")):
        return jc.SweepSpec(controllers=controllers, grid=tuple(jc.GridAxis(*a) for a in axes))

    swept_gain = spec(
        ("theta_b0", 0.0, 0.1, 2), ("q_theta_b", 1.0, 2.0, 2), controllers=("lqr_cm",)
    )
    assert len(Engine(swept_gain, 4, cpus).devices_of("lqr_cm")) == 1
    assert len(Engine(swept_gain, 4, gpus).devices_of("lqr_cm")) == 2
    swept_speed = spec(("omega_d", 5.0, 10.0, 2))
    assert len(Engine(swept_speed, 4, cpus).devices_of("lqr_cm")) == 1
    assert len(Engine(swept_speed, 4, cpus).devices_of("hsmc")) == 2
    scenarios_only = spec(("theta_b0", 0.0, 0.1, 2), ("delta_m_b", 0.0, 10.0, 2))
    assert len(Engine(scenarios_only, 4, cpus).devices_of("lqr_cm")) == 2
