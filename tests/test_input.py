"""Input at the boundary: every value is accepted with its documented type and round-trips,
or is refused with a `ValueError` (CLI: exit 2, one line). Property-based (hypothesis) over
spec documents, gains files, the parameter and gains constructors and CLI argument lists
built from the real flag set, plus the hand-picked cases a hostile tester found.

Budget: `HYPOTHESIS_PROFILE=long` (tests/conftest.py) runs many more examples.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import jaxchair as jc
from jaxchair import cli
from jaxchair._validate import MAX_DEPTH, loads_json, loads_toml, nesting_depth
from jaxchair.io._files import read_gains_file, save_gains
from jaxchair.physics._params import PARAM_NAMES
from jaxchair.sim import SimConfig
from jaxchair.studies.spec import GRID_KEYS, RANDOM_KEYS, SweepSpec, _toml_layout

# -- strategies -----------------------------------------------------------------------

# Every kind of scalar a hostile JSON or TOML document can hold.
scalars = st.one_of(
    st.booleans(),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.sampled_from([10**400, -(2**64), 2**63, 2**31]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=6),
    st.none(),
)
values = st.recursive(
    scalars,
    lambda inner: (
        st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=5), inner, max_size=3)
    ),
    max_leaves=6,
)
# Values that are valid somewhere, so that mutated documents are often accepted too.
plausible = st.sampled_from(
    [0, 1, 2, 3, -1, 0.5, 0.01, 1e-3, 20.0, 1e300, 1e-300, "qsmc", "hsmc", "float32", True, False]
)
anything = st.one_of(values, plausible)

FIELDS = [f.name for f in dataclasses.fields(SweepSpec)]
CONFIG_FIELDS = [f.name for f in dataclasses.fields(jc.SimConfig)]
REALISM_FIELDS = [f.name for f in dataclasses.fields(jc.Realism)]
BASE_SPEC = {
    "controllers": ["qsmc"],
    "grid": [{"name": "theta_b0", "start": 0.0, "stop": 0.1, "count": 2}],
    "config": {"T": 0.01},
}
INPUT_NAMES = ["theta_b0", "omega_d", "delta_m_b", "l", "m_b", "tau_w_max", "noise_theta_b", "c1"]


@st.composite
def spec_documents(draw: st.DrawFn) -> dict:
    """A valid spec with one to three fields, axis entries or table entries replaced."""
    doc = json.loads(json.dumps(BASE_SPEC))
    if draw(st.booleans()):  # a random design instead
        doc["grid"] = []
        doc["random"] = [{"name": "theta_b0", "distribution": "uniform", "a": 0.0, "b": 0.1}]
        doc["samples"] = 3
    for _ in range(draw(st.integers(1, 3))):
        where = draw(
            st.sampled_from(["top", "axis", "fixed", "params", "gains", "config", "realism"])
        )
        value = draw(anything)
        if where == "top":  # today's fields, or the first layout's flat names
            names = FIELDS + CONFIG_FIELDS + REALISM_FIELDS
            doc[draw(st.sampled_from(names) | st.text(max_size=4))] = value
        elif where in ("config", "realism"):
            entries = doc.setdefault(where, {})
            names = CONFIG_FIELDS if where == "config" else REALISM_FIELDS
            if isinstance(entries, dict):
                entries[draw(st.sampled_from(names) | st.text(max_size=3))] = value
        elif where == "axis":
            design = "grid" if doc.get("grid") else "random"
            axes = doc.get(design)
            if isinstance(axes, list) and axes and isinstance(axes[0], dict):
                keys = GRID_KEYS if design == "grid" else RANDOM_KEYS
                axes[0][draw(st.sampled_from(keys) | st.text(max_size=3))] = value
        elif where == "gains":
            gains = doc.setdefault("gains", {})
            if isinstance(gains, dict) and isinstance(gains.setdefault("qsmc", {}), dict):
                gains["qsmc"][draw(st.sampled_from(["c1", "rho1", "k"]))] = value
        else:
            names = INPUT_NAMES if where == "fixed" else list(PARAM_NAMES)
            entries = doc.setdefault(where, {})
            if isinstance(entries, dict):  # not replaced by a top-level mutation
                entries[draw(st.sampled_from(names) | st.text(max_size=3))] = value
    return doc


def assert_one_line_refusal(exc: ValueError) -> None:
    assert str(exc).strip(), "a refusal must say why"


# -- the spec ---------------------------------------------------------------------------


@given(spec_documents())
def test_spec_documents_are_accepted_and_round_trip_or_refused(doc):
    try:
        spec = SweepSpec.from_dict(doc)
    except ValueError as exc:
        assert_one_line_refusal(exc)
        return
    again = SweepSpec.from_dict(json.loads(spec.to_json()))
    assert again == spec and again.to_json() == spec.to_json()
    # Accepted values have exactly the documented types (no bool standing for a number).
    assert type(spec.memory_budget_mb) is float
    for name in ("T", "dt", "theta_fall", "theta_p_max"):
        assert type(getattr(spec.config, name)) is float, name
    for value in (spec.samples, spec.seed, spec.config.control_every, spec.config.delay_periods):
        assert type(value) is int
    assert type(spec.realism.noise_seed) is int and type(spec.realism.motor_reaction) is bool
    assert all(type(v) is float and math.isfinite(v) for v in spec.fixed.values())
    assert all(type(v) is float for g in spec.gains.values() for v in g.values())


@st.composite
def toml_documents(draw: st.DrawFn) -> dict:
    """TOML-shaped documents: [grid] and [random] tables of random shapes, settings."""
    doc: dict = {}
    if draw(st.booleans()):
        doc["grid"] = draw(
            st.dictionaries(
                st.sampled_from(INPUT_NAMES),
                st.one_of(
                    st.tuples(plausible, plausible, st.integers(-1, 4)).map(list),
                    anything,
                ),
                max_size=2,
            )
        )
    else:
        axis = st.fixed_dictionaries(
            {"distribution": st.sampled_from(["uniform", "normal", "lhs", "x"])},
            optional={k: anything for k in ("low", "high", "mean", "std", "hgih")},
        )
        doc["random"] = draw(
            st.dictionaries(st.sampled_from(INPUT_NAMES + ["samples", "seed"]), axis | anything)
        )
    doc.update(draw(st.dictionaries(st.sampled_from(FIELDS), anything, max_size=3)))
    return doc


@pytest.mark.slow
@given(toml_documents())
def test_toml_layouts_are_accepted_or_refused(doc):
    try:
        spec = SweepSpec.from_dict(_toml_layout(dict(doc)))
    except ValueError as exc:
        assert_one_line_refusal(exc)
        return
    assert SweepSpec.from_dict(json.loads(spec.to_json())) == spec


@pytest.mark.parametrize(
    ("toml", "needle"),
    [
        ('motor_reaction = "no"', "motor_reaction: must be true or false"),
        ("T = true", "T: must be a number, got a boolean"),
        ("control_every = true", "control_every: must be an integer, got a boolean"),
        ("fixed = 3", "fixed: must be a table"),
        ("params = [1, 2]", "params: must be a table"),
        ('controllers = "qsmc"', "controllers: must be a list"),
        ("precision = 64", "precision: must be a string"),
        ("chunk_size = 2.0", "chunk_size: must be an integer"),
        ("colour = 1", "unknown key(s) 'colour'"),
        ("[gains]\nqsmc = 5", "gains.qsmc: must be a table"),
        ("[gains.qsmc]\nc1 = 1" + "0" * 400, "an integer of 401 digits is too large"),
        ("[gains.qsmc]\nc1 = [1, 2]", "gains.qsmc.c1: must be a number"),
        ("[gains.qsmc]\nc1 = nan", "gains.qsmc.c1: must be finite"),
        ("[fixed]\nomega_d = inf", "fixed.omega_d: must be finite"),
    ],
)
def test_spec_file_types_are_strict(tmp_path, toml, needle):
    path = tmp_path / "spec.toml"
    grid = "[grid]\ntheta_b0 = [0, 0.1, 2]\n"
    # A setting goes before the [grid] table, a table after it.
    path.write_text(grid + toml if toml.startswith("[") else f"{toml}\n{grid}")
    with pytest.raises(ValueError, match=re.escape(needle)):
        jc.studies.spec.load_spec_toml(path)


def test_random_table_seed_and_misspelt_keys(tmp_path):
    axis = 'theta_b0 = {distribution = "uniform", low = 0, high = 1}'
    path = tmp_path / "spec.toml"
    path.write_text(f"seed = 7\n[random]\nsamples = 3\n{axis}\n")
    assert jc.studies.spec.load_spec_toml(path).seed == 7  # the top-level seed is not replaced by 0
    path.write_text(f"seed = 7\n[random]\nseed = 3\nsamples = 3\n{axis}\n")
    with pytest.raises(ValueError, match="seed is given both"):
        jc.studies.spec.load_spec_toml(path)
    path.write_text(f"[random]\nsamples = 3\n{axis[:-1]}, hgih = 2}}\n")
    with pytest.raises(ValueError, match="unknown key\\(s\\) 'hgih'"):
        jc.studies.spec.load_spec_toml(path)


def test_deep_documents_are_refused_without_recursing(tmp_path):
    deep = "[" * 200_000 + "]" * 200_000
    with pytest.raises(ValueError, match=f"nested deeper than {MAX_DEPTH}"):
        loads_json(deep)
    with pytest.raises(ValueError, match=f"nested deeper than {MAX_DEPTH}"):
        loads_toml(f"a = {deep}")
    (tmp_path / "g.json").write_text(deep)
    with pytest.raises(ValueError, match="nested deeper"):
        read_gains_file(tmp_path / "g.json")
    # Brackets inside strings and comments do not count.
    assert nesting_depth('{"a": "[[[[", "b": [1]}') == 2
    assert nesting_depth("a = '[[[' # [[[[\nb = [[1]]", comments=True) == 2


@pytest.mark.parametrize(
    ("make", "needle"),
    [
        (lambda: {"grid": (("theta_b0", 0, 1, 3),)}, "grid[0]: expected a GridAxis"),
        (
            lambda: {
                "grid": (jc.GridAxis("theta_b0", 0, 1, 3),),
                "gains": {"qsmc": {"c1": [1, 2]}},
                "controllers": ("qsmc",),
            },
            "gains.qsmc.c1: must be a number",
        ),
        (
            lambda: {
                "grid": tuple(
                    jc.GridAxis(n, 0.1, 0.2, 65536)
                    for n in ("theta_b0", "l", "omega_d", "delta_m_b")
                )
            },
            "at most",
        ),
        (lambda: {"grid": (jc.GridAxis("theta_b0", 0, 1, True),)}, "count: must be an integer"),
        (lambda: {"grid": (jc.GridAxis("theta_b0", "0", 1, 3),)}, "start: must be a number"),
    ],
)
def test_spec_api_names_the_field(make, needle):
    with pytest.raises(ValueError, match=re.escape(needle)):
        SweepSpec(**make())


def test_numpy_scalars_are_accepted_as_numbers():
    spec = SweepSpec(
        grid=(jc.GridAxis("theta_b0", np.float32(0.0), np.float64(0.1), np.int64(2)),),
        chunk_size=np.int32(2),
        config=SimConfig(T=np.float32(0.5), control_every=np.int64(1)),
    )
    assert spec.config.T == 0.5 and type(spec.grid[0].count) is int and spec.chunk_size == 2
    config = jc.SimConfig(T=np.float32(0.5), control_every=np.int64(5))
    assert config.n_steps == 500 and type(config.control_every) is int


# -- ranges -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"T": 1e300}, "a run may have at most"),
        ({"dt": 1e-300}, "a run may have at most"),
        ({"T": 1e12}, "a run may have at most"),
        ({"T": 0.01, "delay_periods": 10**9}, "longer than the run's 10 control periods"),
        ({"T": True}, "must be a number, got a boolean"),
        ({"control_every": True}, "must be an integer, got a boolean"),
        ({"T": "1"}, "must be a number, got a string"),
    ],
)
def test_sim_config_bounds_the_run(kwargs, needle):
    with pytest.raises(ValueError, match=re.escape(needle)):
        jc.SimConfig(**kwargs)


# -- gains files and constructors -----------------------------------------------------------

CONTROLLER_NAMES = ["hsmc", "qsmc", "lqr_cm", "lqr_pm"]
gains_documents = st.one_of(
    values,
    st.fixed_dictionaries(
        {
            "controller": st.sampled_from(CONTROLLER_NAMES) | anything,
            "gains": st.dictionaries(
                st.sampled_from(["c1", "c2", "rho1", "eps1", "k1", "q_theta_b"])
                | st.text(max_size=3),
                anything,
                max_size=3,
            )
            | anything,
        },
        optional={"note": anything},
    ),
)


@given(gains_documents)
def test_gains_files_are_accepted_and_round_trip_or_refused(tmp_path_factory, doc):
    folder = tmp_path_factory.mktemp("gains")
    path = folder / "gains.json"
    path.write_text(json.dumps(doc, allow_nan=True))  # NaN literals must be refused
    try:
        controller, gains = read_gains_file(path)
    except ValueError as exc:
        assert_one_line_refusal(exc)
        assert str(path) in str(exc)
        return
    save_gains(folder / "again.json", controller, gains)
    again_controller, again = read_gains_file(folder / "again.json")
    assert again_controller.name == controller.name and again == gains


field_values = st.one_of(
    anything,
    st.lists(st.floats(-10, 10), min_size=1, max_size=3).map(np.asarray),
    st.lists(st.lists(st.floats(0, 1), min_size=2, max_size=2), min_size=1, max_size=2).map(
        np.asarray
    ),
    st.sampled_from([np.float32(0.5), np.int64(2), np.bool_(True), np.nan]),
)


@given(st.dictionaries(st.sampled_from(list(PARAM_NAMES)), field_values, max_size=4))
def test_physical_params_accept_only_physical_numbers(kwargs):
    try:
        params = jc.PhysicalParams(**kwargs)
    except ValueError as exc:
        assert_one_line_refusal(exc)
        return
    for name in PARAM_NAMES:
        value = np.asarray(getattr(params, name))
        assert value.dtype.kind in "iuf" and np.all(np.isfinite(value)), name
    for name in ("m_w", "m_b", "m_p", "r"):
        assert np.all(np.asarray(getattr(params, name)) > 0)


@given(
    st.sampled_from(CONTROLLER_NAMES),
    st.dictionaries(
        st.sampled_from(["c1", "c2", "rho1", "eps2", "k1", "lam"]), field_values, max_size=3
    ),
)
def test_gains_constructors_accept_or_refuse(name, kwargs):
    controller = jc.get_controller(name)
    try:
        gains = controller.make_gains(**kwargs)
    except ValueError as exc:
        assert_one_line_refusal(exc)
        return
    for name in controller.gain_names:
        value = np.asarray(getattr(gains, name))
        assert value.dtype.kind in "iuf" and value.size and np.all(np.isfinite(value)), name


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"theta_b0": "0.2"}, "make_scenario.theta_b0: must be a real number"),
        ({"theta_b0": float("nan")}, "make_scenario.theta_b0: must be finite"),
        ({"omega_d": True}, "make_scenario.omega_d: must be a real number"),
        ({"delta_m_b": [[1.0]]}, "make_scenario.delta_m_b: must be a scalar or a 1-D batch"),
        ({"theta_b0": [0.1, 0.2]}, "make_scenario.theta_b0: one scenario takes a scalar"),
    ],
)
def test_make_scenario_names_the_argument(kwargs, needle):
    with pytest.raises(ValueError, match=re.escape(needle)):
        jc.make_scenario(jc.pendulum(), **kwargs)


def test_simulate_refuses_gains_and_scenarios_of_another_kind():
    scenario = jc.make_scenario(jc.pendulum())
    config = jc.SimConfig(T=0.01)
    with pytest.raises(ValueError, match="takes QSMCGains, got HSMCGains"):
        jc.simulate(jc.pendulum(), jc.qsmc(), scenario, jc.HSMCGains(), config=config)
    with pytest.raises(ValueError, match="its state has 2 coordinates"):
        jc.simulate(jc.pendulum(), jc.qsmc(), jc.make_scenario(jc.conventional()), config=config)
    with pytest.raises(ValueError, match="config: expected a SimConfig, got dict"):
        jc.simulate(jc.pendulum(), jc.qsmc(), scenario, config={"T": 0.01})


# -- the command line: every flag of every command ----------------------------------------

TOKENS = [
    "",
    "0",
    "1",
    "-1",
    "2",
    "0.5",
    "1e-3",
    "20",
    "nan",
    "inf",
    "-inf",
    "1e400",
    "1e300",
    "1e-300",
    "true",
    "abc",
    "0:1:3",
    "-0.3:0.3:3",
    "0:1",
    "1:0",
    "0:1:0",
    "0:1:1e9",
    "theta_b=0.01",
    "c1=2",
    "l=0.25:0.35",
    "m_w=-1:1",
    "r=0",
    "b=x",
    "=1",
    "uniform:0:1",
    "theta_b0=uniform:0:1",
    "theta_b0=normal:0:-1",
    "hsmc",
    "qsmc,hsmc",
    "pid",
    "cvar:0.1",
    "softmax:x",
    "3x3",
    "1x1",
    "none",
    "float16",
    "missing.json",
    "good_gains.json",
    "lqr_gains.json",
    "bad.json",
    "spec.toml",
    "bad.toml",
    "/proc/jaxchair/out",
]


def _commands() -> dict[str, list[argparse.Action]]:
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return {
        name: [a for a in p._actions if a.option_strings and a.dest not in ("help", "debug")]
        for name, p in sub.choices.items()
    }


COMMANDS = _commands()


@st.composite
def command_lines(draw: st.DrawFn) -> list[str]:
    name = draw(st.sampled_from(sorted(COMMANDS)))
    argv = [name]
    if name == "plot":
        argv.append(draw(st.sampled_from(TOKENS)))
    for action in draw(st.lists(st.sampled_from(COMMANDS[name]), max_size=4)):
        argv.append(action.option_strings[-1])
        if action.nargs != 0:
            argv.append(draw(st.sampled_from(TOKENS + [str(c) for c in action.choices or []])))
    return argv


@pytest.fixture
def cli_sandbox(tmp_path, monkeypatch):
    """A working folder with the files TOKENS name, and compute replaced by a marker:
    what matters here is that every input is judged before any compute starts."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "good_gains.json").write_text('{"controller": "qsmc", "gains": {"c1": 1.5}}')
    (tmp_path / "lqr_gains.json").write_text('{"controller": "lqr_pm", "gains": {}}')
    (tmp_path / "bad.json").write_text('{"controller": "qsmc", "gains": {"c1": NaN}}')
    (tmp_path / "spec.toml").write_text("T = 0.01\n[grid]\ntheta_b0 = [0, 0.1, 2]\n")
    (tmp_path / "bad.toml").write_text('motor_reaction = "no"\n[grid]\ntheta_b0 = [0, 1, 2]\n')
    reached = []
    monkeypatch.setattr(cli._app, "computing", lambda *a, **k: reached.append(a) or 0)
    return reached


@given(command_lines())
def test_every_command_line_is_judged_before_compute(capsys, cli_sandbox, argv):
    code = cli.main(argv)
    out, err = capsys.readouterr()
    assert "Traceback" not in err
    if code == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("jaxchair: error: "), (argv, err)
    else:
        assert code == 0 and cli_sandbox, (argv, code, err)


def _cli(capsys, *argv: str) -> tuple[int, str]:
    code = cli.main(list(argv))
    return code, capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["simulate", "--T", "1e300"], "a run may have at most"),
        (["simulate", "--dt", "1e-300"], "a run may have at most"),
        (["simulate", "--T", "1e12"], "a run may have at most"),
        (["simulate", "--T", "0.01", "--delay-periods", "1000000000"], "longer than the run"),
        (["sweep", "--theta-b0", "0:0.1:2", "--T", "1e12"], "a run may have at most"),
        (["tune", "--plant", "m_w=-1:1"], "PhysicalParams.m_w"),
        (["tune", "--plant", "r=0"], "PhysicalParams.r"),
        (["tune", "--delta-m-b", "-60:0"], "PhysicalParams.m_b"),
        (["reproduce", "--gains", "lqr.json"], "does not apply"),
        (["simulate", "--T", "0.01", "--out", "/proc/jaxchair/x.npz"], "cannot be written"),
        (["simulate", "--T", "0.01", "--json", "/proc/jaxchair/x.json"], "cannot be written"),
        (["bench", "--quick", "--out", "/proc/jaxchair/b.json"], "cannot be written"),
        (["tune", "--out", "/proc/jaxchair/t"], "cannot be written"),
        (["reproduce", "--out", "/proc/jaxchair/r"], "cannot be written"),
        (
            [
                "boundary",
                "--theta-b0",
                "0:1:3",
                "--search",
                "theta_b0",
                "--tol",
                "0.1",
                "--out",
                "/proc/jaxchair/b",
            ],
            "cannot be written",
        ),
        (["sweep", "--delta-m-b", "-60:0:3", "--T", "0.01"], "swept values out of range"),
        (["boundary", "--theta-b0", "0:1:3", "--search", "theta_b0", "--tol", "1e-300"], "finer"),
        (["tune", "--risk", "cvar:nan"], "needs a finite number"),
        (["tune", "--plant", "m_b=40:60"], "an m_b range or a delta_m_b range, not both"),
        (["tune", "--tune", "rho1", "--gains", "flat.json"], "from a value <= 0"),
        (["sweep", "--spec", "/dev/zero"], "larger than 64 MiB"),
        (["simulate", "--gains", "/dev/zero"], "larger than 64 MiB"),
        (["simulate", "--noise-seed", str(2**70)], "a seed must be < 2^32"),
        (
            [
                "sweep",
                "--random",
                "theta_b0=uniform:0:1",
                "--samples",
                "3",
                "--noise-seed",
                str(2**32),
            ],
            "< 2^32",
        ),
        (["sweep", "--theta-b0", "0:1:3", "--host-devices", "100000"], "4 per core"),
        (["sweep", "--theta-b0", "0:0.1:3", "--samples", "5"], "belong to a random design"),
        (["sweep", "--theta-b0", "0:0.1:3", "--y", "theta_b0"], "a map needs two different axes"),
        (["sweep", "--theta-b0", "0:0.1:3", "--gains", "q.json", "--gains", "q.json"], "two files"),
        (["tune", "--steps", "1", "--batch", "2"], "CMA-ES baseline needs"),
        (["tune", "--batch", "1000000000", "--baseline", "none"], "would need about"),
        (["tune", "--heldout", "20000x20000", "--baseline", "none"], "would need about"),
    ],
)
def test_cli_refuses_before_compute(capsys, tmp_path, monkeypatch, argv, needle):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "lqr.json").write_text('{"controller": "lqr_pm", "gains": {}}')
    (tmp_path / "q.json").write_text('{"controller": "qsmc", "gains": {}}')
    (tmp_path / "flat.json").write_text('{"controller": "qsmc", "gains": {"rho1": 0}}')
    code, err = _cli(capsys, *argv)
    assert code == 2 and len(err.strip().splitlines()) == 1 and needle in err, err


@pytest.mark.slow
def test_plot_refuses_what_is_not_a_sweep(capsys, tmp_path):
    import xarray as xr

    garbage = tmp_path / "garbage.nc"
    garbage.write_bytes(b"\x89HDF\r\n" + bytes(range(256)) * 4)
    foreign = tmp_path / "foreign.nc"
    xr.Dataset({"x": ("i", np.arange(3.0))}).to_netcdf(foreign)
    for path, needle in ((garbage, "not a readable NetCDF"), (foreign, "not a jaxchair sweep")):
        code, err = _cli(capsys, "plot", str(path))
        assert code == 2 and len(err.strip().splitlines()) == 1 and needle in err, err
    spec = SweepSpec(
        controllers=("qsmc",),
        grid=(jc.GridAxis("theta_b0", 0.0, 0.1, 2),),
        config=SimConfig(T=0.01),
    )
    ds = jc.run_sweep(spec, progress=False)
    ds.drop_vars("fell").to_netcdf(tmp_path / "partial.nc")
    code, err = _cli(capsys, "plot", str(tmp_path / "partial.nc"))
    assert code == 2 and "lacks fell" in err, err
    ds.to_netcdf(tmp_path / "whole.nc")
    truncated = tmp_path / "truncated.nc"
    truncated.write_bytes((tmp_path / "whole.nc").read_bytes()[:2000])
    code, err = _cli(capsys, "plot", str(truncated))
    assert code == 2 and len(err.strip().splitlines()) == 1, err


def test_failures_during_a_run_exit_1_in_one_line(capsys, tmp_path, monkeypatch):
    import jaxchair.studies.runner as runner

    def broken(*args, **kwargs):
        raise ValueError("the integrator met a singular mass matrix")

    monkeypatch.setattr(runner, "run_scenario", broken)
    code, err = _cli(capsys, "simulate", "--T", "0.01")
    assert code == 1 and err.strip() == (
        "jaxchair: the run failed: the integrator met a singular mass matrix"
    )
    monkeypatch.setenv("JAXCHAIR_DEBUG", "1")
    code, err = _cli(capsys, "simulate", "--T", "0.01")
    assert code == 1 and "Traceback" in err and err.strip().endswith("singular mass matrix")


@pytest.mark.slow
def test_a_write_that_fails_after_compute_exits_1_in_one_line(capsys, tmp_path, monkeypatch):
    import jaxchair.io as io  # the face the CLI writes through

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(io, "write_json", full_disk)
    code, err = _cli(capsys, "simulate", "--T", "0.01", "--json", str(tmp_path / "m.json"))
    assert code == 1 and len(err.strip().splitlines()) == 1
    assert "writing the results failed" in err and "No space left" in err


@pytest.mark.slow
def test_valid_inputs_still_run(capsys, tmp_path):
    out = tmp_path / "m.json"
    code, err = _cli(capsys, "simulate", "--T", "0.01", "--json", str(out))
    assert code == 0, err
    assert json.loads(Path(out).read_text())["metrics"]["balanced"] in (True, False)


def test_memory_is_judged_before_compute(capsys, tmp_path, monkeypatch):
    import jaxchair._validate as validate

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(validate, "physical_memory_bytes", lambda: 2**20)  # a 1 MiB machine
    code, err = _cli(capsys, "simulate", "--T", "10", "--out", "run.npz")
    assert code == 2 and "would need about" in err and "--out trajectory" in err, err
    code, err = _cli(capsys, "sweep", "--theta-b0", "0:0.1:200", "--T", "0.01")
    assert code == 2 and "would need about" in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "jaxchair-results").exists()  # refused before writing anything


@pytest.mark.slow
def test_sweep_says_how_much_work_it_is(capsys, tmp_path):
    argv = ["sweep", "--controllers", "qsmc", "--theta-b0", "0:0.1:3", "--T", "0.01"]
    code, err = _cli(capsys, *argv, "--out", str(tmp_path / "s"))
    assert code == 0, err
    assert "3 scenarios x 1 controllers x 10 steps = 30 scenario-steps" in err


@pytest.mark.slow
def test_import_has_no_side_effects():
    """`import jaxchair` leaves matplotlib's backend and XLA_FLAGS as the caller set them."""
    import os
    import subprocess
    import sys

    code = (
        "import os, jaxchair, matplotlib; "
        "print(matplotlib.get_backend(), os.environ.get('XLA_FLAGS', '<unset>'))"
    )
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env["MPLBACKEND"] = "svg"
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    assert out.stdout.split() == ["svg", "<unset>"], out.stdout
