"""Trainable policies (`policy_cm`, `policy_pm`) and their files.

A fresh policy is its base law bit for bit; its gradient matches finite differences; a
policy file round-trips bit for bit and every command's `--gains FILE` reads it; a bad or
foreign policy file is refused in one line.
"""

from __future__ import annotations

import copy
import dataclasses
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from jax.flatten_util import ravel_pytree

import jaxchair as jc
from jaxchair.cli import main
from jaxchair.control import get_controller, init_policy, is_policy, network_arrays
from jaxchair.control.policy import FEATURES, RESIDUAL_SCALE, with_network
from jaxchair.io import (
    gains_to_dict,
    params_checksum,
    parse_policy_document,
    policy_document,
    read_gains_file,
    save_gains,
)
from jaxchair.studies.runner import run_scenario

POLICIES = {"policy_cm": ("conventional", "lqi_cm"), "policy_pm": ("pendulum", "lqi_pm")}


def trained_like(name: str, seed: int = 1, dtype=np.float64, hidden=(8, 6)):
    """A policy with every layer nonzero (as after training): a fresh draw whose last layer
    is then drawn too, small, so that the residual is a few N·m."""
    controller = get_controller(name)
    gains = init_policy(jax.random.key(seed), controller, hidden=hidden, dtype=dtype)
    arrays = {k: np.asarray(v) for k, v in network_arrays(gains.network).items()}
    rng = np.random.default_rng(seed)
    last = max(int(k.split(".")[1]) for k in arrays)
    for part in ("weight", "bias"):
        key = f"layers.{last}.{part}"
        arrays[key] = rng.normal(0.0, 0.05, arrays[key].shape).astype(dtype)
    return controller, with_network(gains, arrays)


def leaves_bits(gains) -> list[tuple[str, bytes]]:
    return [(str(np.asarray(x).dtype), np.asarray(x).tobytes()) for x in jax.tree.leaves(gains)]


# -- the gains pytree -------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(POLICIES))
def test_default_gains_are_the_base_gains_and_a_zero_output_network(name):
    model, base_name = POLICIES[name]
    controller, base = get_controller(name), get_controller(base_name)
    assert is_policy(controller) and not is_policy(base)
    gains = controller.gains_type()
    assert controller.gain_names == (*base.gain_names, "network")
    for n in base.gain_names:
        assert getattr(gains, n) == getattr(base.default_gains, n)
    arrays = network_arrays(gains.network)
    assert np.shape(arrays["layers.0.weight"]) == (32, len(FEATURES[model]))
    assert np.shape(arrays["layers.2.weight"]) == (len(RESIDUAL_SCALE[model]), 32)
    assert not np.any(arrays["layers.2.weight"]) and not np.any(arrays["layers.2.bias"])
    assert np.any(arrays["layers.0.weight"])  # hidden layers drawn, not zero
    assert leaves_bits(controller.gains_type()) == leaves_bits(gains)  # fixed seed


def test_init_policy_draws_from_its_key_with_the_last_layer_zero():
    controller = get_controller("policy_pm")
    a = init_policy(jax.random.key(7), controller, hidden=(5, 4, 3))
    b = init_policy(jax.random.key(7), controller, hidden=(5, 4, 3))
    c = init_policy(jax.random.key(8), controller, hidden=(5, 4, 3))
    assert leaves_bits(a) == leaves_bits(b) != leaves_bits(c)
    arrays = network_arrays(a.network)
    assert [np.shape(arrays[f"layers.{i}.weight"]) for i in range(4)] == [
        (5, 7),
        (4, 5),
        (3, 4),
        (2, 3),
    ]
    assert not np.any(arrays["layers.3.weight"]) and not np.any(arrays["layers.3.bias"])
    with pytest.raises(ValueError, match="is not a policy"):
        init_policy(jax.random.key(0), get_controller("lqr_pm"))
    with pytest.raises(ValueError, match="hidden widths"):
        init_policy(jax.random.key(0), controller, hidden=(4, 0))


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        ({"layers.0.weight": np.zeros((32, 6))}, "6 columns, expected 7"),
        ({"layers.0.bias": np.zeros(31)}, "expected (32,)"),
        ({"layers.2.weight": np.zeros((3, 32)), "layers.2.bias": np.zeros(3)}, "3 outputs"),
        ({"layers.1.weight": np.full((32, 32), np.nan)}, "must be finite"),
        ({"layers.1.bias": np.zeros(32, dtype=np.int64)}, "real floats"),
        ({"layers.9.weight": np.zeros((2, 32))}, "layers.3.weight is missing"),
        ({"layer.0.weight": np.zeros((32, 7))}, "unknown array"),
    ],
)
def test_bad_networks_are_refused_naming_the_array(change, needle):
    arrays = {
        k: np.asarray(v)
        for k, v in network_arrays(jc.control.PolicyPendulumGains().network).items()
    }
    with pytest.raises(ValueError, match="PolicyPendulumGains.network") as info:
        jc.control.PolicyPendulumGains(network={**arrays, **change})
    assert needle in str(info.value) and "\n" not in str(info.value)


@pytest.mark.slow
def test_ravel_pytree_rebuilds_working_gains_under_jit():
    """The flat-parameter strategy of the tuner: one float vector, unravelled inside jit,
    gives the same torques as the gains themselves."""
    controller, gains = trained_like("policy_pm")
    flat, unravel = ravel_pytree(gains)
    assert flat.dtype == jnp.float64 and flat.ndim == 1
    n_net = sum(np.size(a) for a in network_arrays(gains.network).values())
    assert flat.size == n_net + len(controller.gain_names) - 1
    model = jc.pendulum()
    scenario = jc.make_scenario(model, theta_b0=0.1, omega_d=3.0)
    state = jc.ChairState(q=jnp.array([0.1, 0.2, -0.05]), dq=jnp.array([0.3, 2.5, 0.1]))

    def torques(g):
        cg = controller.prepare(scenario.nominal, scenario.reference, g)
        memory = controller.init_state(state, scenario.nominal, scenario.reference, cg)
        memory = dataclasses.replace(
            memory, speed_integral=memory.speed_integral + 0.4, t_prev=memory.t_prev + 0.1
        )
        tau, _, new = controller.control(
            state, jnp.asarray(0.2), scenario.reference, scenario.nominal, cg, memory
        )
        return tau, new.speed_integral

    rebuilt = controller.make_gains(**gains_to_dict(gains))  # the spec's and --gain's path
    # One program for all three (each compile costs seconds): unravelled, as given, rebuilt.
    got, want, again = jax.jit(lambda v, g, h: (torques(unravel(v)), torques(g), torques(h)))(
        flat, gains, rebuilt
    )
    for a, b in ((got, want), (again, want)):
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])
    np.testing.assert_allclose(want[1], 0.4 + 0.1 * (2.5 - 3.0), rtol=1e-15)
    assert np.all(np.abs(want[0]) > 0)


# -- closed loop -------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(POLICIES))
def test_a_fresh_policy_is_its_base_law_bit_for_bit(name):
    model, base = POLICIES[name]
    config = jc.SimConfig(T=0.2)
    realism = jc.Realism(tau_w_max=60.0, motor_lag=0.01, noise_theta_b=0.002)
    ref = run_scenario(model, base, theta_b0=0.15, omega_d=4.0, config=config, realism=realism)
    fresh = init_policy(jax.random.key(3), get_controller(name), hidden=(8, 8))
    got = run_scenario(
        model, name, theta_b0=0.15, omega_d=4.0, gains=fresh, config=config, realism=realism
    )
    for key in ("q", "dq", "tau", "tau_cmd", "cost_to_go", "speed_integral"):
        np.testing.assert_array_equal(got.trajectory[key], ref.trajectory[key], err_msg=key)
    assert not np.any(got.trajectory["residual_w"])


@pytest.mark.slow
def test_policy_torques_are_clipped_by_the_actuator_path():
    controller, gains = trained_like("policy_pm")
    arrays = {k: np.asarray(v) for k, v in network_arrays(gains.network).items()}
    arrays["layers.2.bias"] = np.array([20.0, 0.0])  # tanh(≈20) = 1: +100 N·m on the wheel
    gains = with_network(gains, arrays)
    result = run_scenario(
        "pendulum",
        "policy_pm",
        theta_b0=0.0,
        omega_d=0.0,
        gains=gains,
        config=jc.SimConfig(T=0.02),
        realism=jc.Realism(tau_w_max=30.0),
    )
    commanded, applied = result.trajectory["tau_cmd"][:, 0], result.trajectory["tau"][:, 0]
    assert np.all(commanded > 30.0)  # base ≈ 0 at rest, plus the saturated residual
    np.testing.assert_array_equal(applied, np.clip(commanded, -30.0, 30.0))
    np.testing.assert_allclose(result.trajectory["residual_w"], 100.0, rtol=1e-12)


@pytest.mark.slow
def test_gradient_through_a_rollout_matches_central_differences():
    controller, gains = trained_like("policy_pm", seed=4, hidden=(6, 5))
    model = jc.pendulum()
    scenario = jc.make_scenario(model, theta_b0=0.1, omega_d=2.0)
    config = jc.SimConfig(T=0.04)
    network_flat, unravel = ravel_pytree(gains.network)

    @jax.jit
    def cost(v):
        run = jc.simulate(
            model, controller, scenario, with_network_traced(gains, unravel(v)), config
        )
        q, dq = run.trajectory["q"], run.trajectory["dq"]
        return jnp.sum(q[:, 0] ** 2 + 0.1 * (dq[:, 1] - 2.0) ** 2 + q[:, 2] ** 2)

    grad = jax.grad(cost)(network_flat)
    assert np.all(np.isfinite(grad)) and np.count_nonzero(grad) > network_flat.size // 2
    rng = np.random.default_rng(0)
    eps = 1e-6
    for _ in range(3):
        d = rng.normal(size=network_flat.shape)
        d /= np.linalg.norm(d)
        fd = (cost(network_flat + eps * d) - cost(network_flat - eps * d)) / (2 * eps)
        np.testing.assert_allclose(grad @ d, fd, rtol=1e-6, atol=1e-12)


def with_network_traced(gains, network):
    """`gains` with a traced network, bypassing the constructor (as `unravel` does)."""
    leaves, treedef = jax.tree.flatten(gains)
    n_net = len(jax.tree.leaves(gains.network))
    return jax.tree.unflatten(treedef, [*leaves[:-n_net], *jax.tree.leaves(network)])


# -- policy files ----------------------------------------------------------------------


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("name", sorted(POLICIES))
def test_policy_file_round_trip_is_bitwise(tmp_path, name, dtype):
    controller, gains = trained_like(name, dtype=dtype)
    gains = dataclasses.replace(gains, r_w=1.2345678901234567e-4)
    path = tmp_path / "policy.json"
    save_gains(path, controller, gains)
    found, loaded = read_gains_file(path)
    assert found.name == name and type(loaded) is type(gains)
    assert leaves_bits(loaded) == leaves_bits(gains)
    doc = json.loads(path.read_text())
    assert doc["format"] == "jaxchair-policy" and doc["dtype"] == np.dtype(dtype).name
    assert doc["options"]["hidden"] == [8, 6]
    assert jc.load_gains(path, controller) is not None


def policy_doc(name: str = "policy_pm") -> dict:
    controller, gains = trained_like(name)
    return policy_document(controller, gains)


def resum(doc: dict) -> dict:
    """`doc` with its checksum recomputed (a mutation the checksum would otherwise catch)."""
    doc["sha256"] = params_checksum({k: np.asarray(v) for k, v in doc["params"].items()})
    return doc


def _set(doc, path, value, checksum=False):
    doc = copy.deepcopy(doc)
    node = doc
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return resum(doc) if checksum else doc


def _drop(doc, key):
    doc = copy.deepcopy(doc)
    del doc[key]
    return doc


W0 = ("params", "layers.0.weight")
BAD_DOCUMENTS = [
    (lambda d: _set(d, ("format",), "jaxchair-gains"), "format 'jaxchair-gains'"),
    (lambda d: _set(d, ("version",), 2), "version 2 is not supported"),
    (lambda d: _set(d, ("version",), True), "version: must be an integer"),
    (lambda d: _drop(d, "sha256"), "missing key(s) sha256"),
    (lambda d: _set(d, ("extra",), 1), "unknown key(s) 'extra'"),
    (lambda d: _set(d, ("controller",), "lqr_pm"), "'lqr_pm' is not a policy"),
    (lambda d: _set(d, ("controller",), "pid"), "unknown controller 'pid'"),
    (lambda d: _set(d, ("controller",), "policy_cm"), "options.base"),
    (lambda d: _set(d, (*W0[:1], W0[1], 0, 0), d[W0[0]][W0[1]][0][0] + 1e-9), "sha256 does not"),
    (lambda d: _set(d, (*W0, 0, 0), None), "must hold numbers only, got null"),
    (lambda d: _set(d, (*W0, 0, 0), True), "must hold numbers only, got bool"),
    (lambda d: _set(d, (*W0, 0), [1.0]), "not a rectangular array"),
    (lambda d: _set(d, W0, [[0.0] * 6] * 8, checksum=True), "6 columns, expected 7"),
    (lambda d: _set(d, ("params", "layers.0.bias"), [0.0, 0.0], checksum=True), "expected (8,)"),
    (lambda d: _set(d, ("options", "feature_scale", 0), 0.2), "options.feature_scale"),
    (lambda d: _set(d, ("options", "hidden"), [8, 8]), "hidden widths are [8, 6]"),
    (lambda d: _set(d, ("options", "activation"), "relu"), "options.activation"),
    (lambda d: _set(d, ("dtype",), "float16"), "dtype: must be one of"),
    (lambda d: _set(d, ("dtype",), "float32"), "not float32 numbers"),
    (lambda d: _set(d, ("gains", "q_theta_b"), -1.0), "q_theta_b: must be > 0"),
    (lambda d: _set(d, ("gains", "zeta"), 1.0), "unknown gain(s) ['zeta']"),
    (lambda d: _set(d, ("gains", "network"), 1.0), "'network' belongs in params"),
    (lambda d: _set(d, ("params",), []), "params: must be a table"),
]


@pytest.mark.parametrize(("mutate", "needle"), BAD_DOCUMENTS)
def test_bad_policy_files_are_refused_in_one_line(tmp_path, mutate, needle):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(mutate(policy_doc())))
    with pytest.raises(ValueError) as info:
        read_gains_file(path)
    message = str(info.value)
    assert needle in message and str(path) in message and "\n" not in message


def test_a_policy_needs_a_policy_file_and_a_policy_file_its_controller(tmp_path):
    path = tmp_path / "plain.json"
    path.write_text(json.dumps({"controller": "policy_pm", "gains": {"q_theta_b": 1.0}}))
    with pytest.raises(ValueError, match="is a policy: its file is a policy file"):
        read_gains_file(path)
    policy = tmp_path / "policy.json"
    policy.write_text(json.dumps(policy_doc()))
    with pytest.raises(ValueError, match="is for controller 'policy_pm', not 'lqi_pm'"):
        jc.load_gains(policy, get_controller("lqi_pm"))


def test_a_policy_that_is_not_finite_is_not_written(tmp_path):
    controller, gains = trained_like("policy_cm")
    bad = with_network_traced(gains, jax.tree.map(lambda a: a * np.nan, gains.network))
    with pytest.raises(ValueError, match="must be finite"):
        save_gains(tmp_path / "p.json", controller, bad)
    assert not (tmp_path / "p.json").exists()


def json_values():
    scalars = st.one_of(
        st.none(),
        st.booleans(),
        st.integers(-3, 3),
        st.floats(allow_nan=False, allow_infinity=False),
        st.text(max_size=4),
    )
    return st.recursive(
        scalars,
        lambda inner: (
            st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=4), inner, max_size=3)
        ),
        max_leaves=6,
    )


VALID = None


def valid_doc() -> dict:
    global VALID
    if VALID is None:
        VALID = policy_doc()
    return copy.deepcopy(VALID)


def _paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node[:2]):
            yield from _paths(v, (*prefix, i))


@given(st.data(), json_values(), st.booleans())
def test_a_mutated_policy_document_is_read_exactly_or_refused_in_one_line(data, value, fix_sum):
    doc = valid_doc()
    paths = [p for p in _paths(doc) if p]
    path = data.draw(st.sampled_from(paths))
    mutated = _set(doc, path, value)
    if fix_sum and isinstance(mutated.get("params"), dict):
        try:
            mutated = resum(mutated)
        except Exception:  # noqa: BLE001 - params no longer arrays: the parser must say so
            pass
    try:
        controller, gains = parse_policy_document(mutated)
    except ValueError as exc:
        assert "\n" not in str(exc) and str(exc)
        return
    again = policy_document(controller, gains)  # what it read is a valid policy, exactly
    assert parse_policy_document(again)[0].name == controller.name
    assert json.loads(json.dumps(again)) == again


def test_spec_gains_hold_a_network_exactly():
    controller, gains = trained_like("policy_pm")
    spec = jc.SweepSpec(
        controllers=("policy_pm",),
        grid=(jc.GridAxis("theta_b0", -0.1, 0.1, 2),),
        gains={"policy_pm": gains_to_dict(gains)},
    )
    again = jc.SweepSpec.from_dict(json.loads(spec.to_json()))
    assert again == spec and again.to_json() == spec.to_json()
    rebuilt = controller.make_gains(**spec.gains["policy_pm"])
    assert leaves_bits(rebuilt) == leaves_bits(gains)
    with pytest.raises(ValueError, match="sweep spec: gains.policy_pm.network.layers.0.weight"):
        jc.SweepSpec(
            controllers=("policy_pm",),
            grid=(jc.GridAxis("theta_b0", -0.1, 0.1, 2),),
            gains={"policy_pm": {"network": {"layers.0.weight": [[1.0, "x"]]}}},
        )


# -- the command line --------------------------------------------------------------------


@pytest.fixture
def policy_file(tmp_path: Path) -> tuple[Path, object]:
    controller, gains = trained_like("policy_pm", seed=5)
    path = tmp_path / "policy.json"
    save_gains(path, controller, gains)
    return path, gains


@pytest.mark.slow
def test_simulate_and_sweep_run_a_policy_file(capsys, tmp_path, policy_file):
    path, gains = policy_file
    out = tmp_path / "m.json"
    args = ["--T", "0.05", "--theta-b0", "0.1", "--omega-d", "2", "--tau-w-max", "150"]
    assert main(["simulate", "--controller", "policy_pm", "--gains", str(path), *args,
                 "--json", str(out), "--out", str(tmp_path / "t.nc")]) == 0  # fmt: skip
    doc = json.loads(out.read_text())
    assert doc["gains"]["network"]["hidden"] == [8, 6]
    import xarray as xr

    with xr.open_dataset(tmp_path / "t.nc") as trajectory:  # the residual, with its units
        assert trajectory["residual_p"].attrs["units"] == "N m"
        assert np.all(np.abs(trajectory["residual_p"].values) > 0)
    sweep = tmp_path / "s"
    grid = ["--theta-b0", "0.1:0.2:2", "--omega-d", "2", "--T", "0.05", "--tau-w-max", "150"]
    code = main(["sweep", "--controllers", "policy_pm,lqi_pm", "--gains", str(path), *grid,
                 "--out", str(sweep), "--quiet", "--host-devices", "1"])  # fmt: skip
    assert code == 0
    with xr.open_dataset(sweep / "sweep.nc") as ds:
        assert list(ds["controller_name"].values) == ["policy_pm", "lqi_pm"]
        swept, base = ds["energy_w"].values
    assert swept[0] == pytest.approx(doc["metrics"]["energy_w"], rel=1e-12)
    assert not np.allclose(swept, base, rtol=1e-9, atol=0)  # the file's network acted


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["simulate", "--controller", "lqi_pm"], "is for controller 'policy_pm', not 'lqi_pm'"),
        (["simulate", "--controller", "policy_pm", "--gain", "network=1"], "network"),
        (["reproduce"], "does not apply: reproduce runs hsmc and qsmc"),
    ],
)
def test_policy_file_misuse_is_refused_in_one_line(capsys, tmp_path, policy_file, argv, needle):
    code = main([*argv, "--gains", str(policy_file[0]), "--T", "0.01"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and needle in err and len(err.splitlines()) == 1


def test_a_damaged_policy_file_is_refused_in_one_line(capsys, tmp_path, policy_file):
    doc = json.loads(policy_file[0].read_text())
    doc["params"]["layers.1.bias"][0] += 0.5
    bad = tmp_path / "damaged.json"
    bad.write_text(json.dumps(doc))
    for argv in (["simulate", "--controller", "policy_pm"], ["sweep", "--theta-b0", "0:0.1:2"]):
        code = main([*argv, "--gains", str(bad), "--T", "0.01"])
        err = capsys.readouterr().err.strip()
        assert code == 2 and "sha256 does not match" in err and str(bad) in err
        assert len(err.splitlines()) == 1
