"""Validation of parameters, gains and configuration; parameters as pytrees."""

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import jaxchair as jc

POSITIVE = ["m_w", "m_b", "m_p", "r"]
NONNEGATIVE = ["J_w", "J_b", "J_p", "l", "l_p", "b", "g", "b_w", "b_p"]


def names(cls, field):
    """A regex matching an error message that names `cls.field` (not a longer field)."""
    return re.escape(f"{cls}.{field}:")


def test_param_names_and_defaults():
    assert jc.physics.PARAM_NAMES == (
        "m_w", "m_b", "m_p", "J_w", "J_b", "J_p", "r", "l", "l_p", "b", "g", "b_w", "b_p",
        "slope", "lean",
    )  # fmt: skip
    assert set(jc.physics.PARAM_UNITS) == set(jc.physics.PARAM_NAMES)
    table_2 = dict(
        m_w=16.0, m_b=48.0, m_p=15.45, J_w=0.64, J_b=0.0, J_p=0.19,
        r=0.26, l=0.3, l_p=0.2, b=0.0, g=9.81, b_w=0.0, b_p=0.0, slope=0.0, lean=0.0,
    )  # fmt: skip
    for name, value in table_2.items():
        assert getattr(jc.TABLE_2, name) == value, name


@pytest.mark.parametrize("field", POSITIVE)
@pytest.mark.parametrize("value", [0.0, -1.0])
def test_nonpositive_mass_or_radius_rejected(field, value):
    with pytest.raises(ValueError, match=names("PhysicalParams", field)):
        jc.PhysicalParams(**{field: value})


@pytest.mark.parametrize("field", NONNEGATIVE)
def test_negative_inertia_or_length_rejected(field):
    with pytest.raises(ValueError, match=names("PhysicalParams", field)):
        jc.PhysicalParams(**{field: -0.1})
    # Zero is allowed for these (the paper's J_b = 0, b = 0; g = 0 is free motion).
    assert getattr(jc.PhysicalParams(**{field: 0.0}), field) == 0.0


@pytest.mark.parametrize("field", jc.physics.PARAM_NAMES)
@pytest.mark.parametrize("bad", [np.nan, np.inf, "heavy", 1 + 2j])
def test_non_numbers_rejected(field, bad):
    with pytest.raises(ValueError, match=names("PhysicalParams", field)):
        jc.PhysicalParams(**{field: bad})


@pytest.mark.parametrize("field", jc.physics.PARAM_NAMES)
def test_nan_inside_a_batch_rejected(field):
    good = getattr(jc.TABLE_2, field) + 1.0
    with pytest.raises(ValueError, match=names("PhysicalParams", field)):
        jc.PhysicalParams(**{field: jnp.array([good, jnp.nan, good])})


@pytest.mark.parametrize("field", jc.physics.PARAM_NAMES)
def test_two_dimensional_rejected(field):
    value = getattr(jc.TABLE_2, field) + 1.0
    with pytest.raises(ValueError, match=names("PhysicalParams", field)):
        jc.PhysicalParams(**{field: np.full((2, 2), value)})


def test_mismatched_batch_shapes_rejected():
    with pytest.raises(ValueError, match=names("PhysicalParams", "m_b")) as info:
        jc.PhysicalParams(m_w=np.array([16.0, 17.0]), m_b=np.array([40.0, 48.0, 60.0]))
    assert "m_w" in str(info.value)
    # Matching batches (and scalars beside them) are fine.
    p = jc.PhysicalParams(m_w=np.array([16.0, 17.0]), m_b=np.array([40.0, 48.0]))
    assert np.shape(p.m_b) == (2,)


def test_replace_and_perturbed():
    assert jc.TABLE_2.replace(m_b=60.0).m_b == 60.0
    assert jc.physics.perturbed(jc.TABLE_2, m_b=20.0).m_b == 68.0
    assert jc.physics.perturbed(jc.TABLE_2, m_b=-20.0, l=0.05).l == pytest.approx(0.35)
    assert jc.TABLE_2.m_b == 48.0  # frozen, unchanged
    with pytest.raises(ValueError, match=names("PhysicalParams", "m_b")):
        jc.physics.perturbed(jc.TABLE_2, m_b=-60.0)  # plant mass -12 kg
    with pytest.raises(ValueError, match=names("PhysicalParams", "m_b")):
        jc.physics.perturbed(jc.TABLE_2, m_b=-48.0)  # plant mass 0
    with pytest.raises(ValueError, match=names("PhysicalParams", "r")):
        jc.TABLE_2.replace(r=0.0)
    with pytest.raises(ValueError, match="mass"):
        jc.physics.perturbed(jc.TABLE_2, mass=1.0)
    with pytest.raises(ValueError, match="mass"):
        jc.TABLE_2.replace(mass=1.0)
    with pytest.raises(ValueError, match=names("PhysicalParams", "m_b")):
        jc.make_scenario(jc.conventional(), delta_m_b=-50.0)


@pytest.mark.parametrize("field", ["omega_d", "theta_w0"])
def test_reference_rejects_non_finite(field):
    with pytest.raises(ValueError, match=names("Reference", field)):
        jc.Reference(**{field: np.nan})


# --- gains -------------------------------------------------------------------------------

GAIN_RULES = {
    jc.HSMCGains: {"c1": "pos", "c2": "pos", "alpha": "any", "beta": "any", "k1": "nn", "k2": "nn"},
    jc.QSMCGains: {"c1": "pos", "c2": "pos", "rho1": "nn", "rho2": "nn", "eps1": "pos", "eps2": "pos"},
}  # fmt: skip
GAIN_CASES = [(cls, f, rule) for cls, rules in GAIN_RULES.items() for f, rule in rules.items()]


@pytest.mark.parametrize(("cls", "field", "rule"), GAIN_CASES)
def test_gain_validation(cls, field, rule):
    for bad in (np.nan, np.inf):
        with pytest.raises(ValueError, match=names(cls.__name__, field)):
            cls(**{field: bad})
    if rule in ("pos", "nn"):
        with pytest.raises(ValueError, match=names(cls.__name__, field)):
            cls(**{field: -1.0})
    if rule == "pos":
        with pytest.raises(ValueError, match=names(cls.__name__, field)):
            cls(**{field: 0.0})
    else:
        assert getattr(cls(**{field: 0.0}), field) == 0.0


def test_paper_gains():
    assert jc.HSMCGains() == jc.HSMCGains(c1=1.5, c2=0.05, alpha=1.0, beta=0.03, k1=1.0, k2=0.36)
    assert jc.QSMCGains() == jc.QSMCGains(c1=1.0, c2=0.4, rho1=0.2, rho2=0.2, eps1=0.05, eps2=0.05)
    with pytest.raises(ValueError, match="eps1"):
        jc.QSMCGains(eps1=0)
    with pytest.raises(ValueError, match="c1"):
        jc.HSMCGains(c1=-1)


@pytest.mark.parametrize("name", ["hsmc", "qsmc"])
def test_make_gains(name):
    controller = jc.get_controller(name)
    assert controller.make_gains() == controller.default_gains
    gains = controller.make_gains(c1=2.5)
    assert gains.c1 == 2.5 and gains.c2 == controller.default_gains.c2
    with pytest.raises(ValueError, match="unknown"):
        controller.make_gains(unknown=1)
    with pytest.raises(ValueError, match=names(controller.gains_type.__name__, "c2")):
        controller.make_gains(c2=-3.0)
    assert controller.gain_names == tuple(GAIN_RULES[controller.gains_type])


# --- configuration and registries ---------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"dt": 0.0}, "dt"),
        ({"dt": -1e-3}, "dt"),
        ({"dt": float("nan")}, "dt"),
        ({"T": 0.0}, "T"),
        ({"T": 1.0005}, "T"),  # not a whole number of 1 ms steps
        ({"T": 1e-4}, "T"),  # shorter than one step
        ({"control_every": 0}, "control_every"),
        ({"control_every": -2}, "control_every"),
        ({"control_every": 2.0}, "control_every"),
        ({"T": 1.0, "control_every": 3}, "control_every"),  # 1000 steps, periods of 3
        ({"theta_fall": 0.0}, "theta_fall"),
        ({"theta_p_max": -1.0}, "theta_p_max"),
    ],
)
def test_sim_config_rejects(kwargs, field):
    with pytest.raises(ValueError, match=names("SimConfig", field)):
        jc.SimConfig(**kwargs)


def test_sim_config_accepts():
    assert jc.SimConfig().n_steps == 20000
    assert jc.SimConfig(T=0.3, dt=1e-3).n_steps == 300  # 0.3 / 1e-3 is not exact in binary
    assert jc.SimConfig(T=1.0, control_every=5).n_steps == 1000
    assert jc.SimConfig(T=1.0, dt=2.5e-4).n_steps == 4000


def test_unknown_names_rejected():
    with pytest.raises(ValueError, match="pid"):
        jc.get_controller("pid")
    with pytest.raises(ValueError, match="unicycle"):
        jc.get_model("unicycle")
    # The paper's pairings (other registered controllers, e.g. LQR, come on top).
    assert {"hsmc": "conventional", "qsmc": "pendulum"}.items() <= jc.control.DEFAULT_MODEL.items()
    assert {"hsmc", "qsmc"} <= set(jc.control.CONTROLLERS)


# --- pytrees -----------------------------------------------------------------------------


def test_params_pytree_leaves():
    leaves = jax.tree_util.tree_leaves(jc.TABLE_2)
    assert len(leaves) == len(jc.physics.PARAM_NAMES) == 15
    assert leaves == [getattr(jc.TABLE_2, n) for n in jc.physics.PARAM_NAMES]
    rebuilt = jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(jc.TABLE_2), leaves)
    assert rebuilt == jc.TABLE_2
    assert len(jax.tree_util.tree_leaves(jc.QSMCGains())) == 6


def test_params_through_jit():
    @jax.jit
    def m11(p):
        return p.m_b * p.l**2 + p.J_b

    assert float(m11(jc.TABLE_2)) == pytest.approx(48 * 0.09)
    assert float(m11(jc.TABLE_2.replace(m_b=60.0))) == pytest.approx(60 * 0.09)
    doubled = jax.jit(lambda p: jax.tree_util.tree_map(lambda x: 2 * x, p))(jc.TABLE_2)
    assert isinstance(doubled, jc.PhysicalParams) and float(doubled.m_b) == 96.0


def test_params_through_vmap():
    m_b = jnp.array([30.0, 48.0, 68.0])
    batch = jc.TABLE_2.replace(m_b=m_b)
    in_axes = jax.tree_util.tree_map(lambda x: 0 if np.ndim(x) else None, batch)
    q, dq = jnp.array([0.2, 0.0]), jnp.array([0.5, 1.0])

    def gravity_torque(p):
        return jc.physics.conventional_terms(q, dq, p)[2][0]

    out = jax.vmap(gravity_torque, in_axes=(in_axes,))(batch)
    expected = [float(gravity_torque(jc.TABLE_2.replace(m_b=float(m)))) for m in m_b]
    np.testing.assert_allclose(out, expected, rtol=1e-14)
    np.testing.assert_allclose(out, -m_b * 9.81 * 0.3 * np.sin(0.2), rtol=1e-14)

    # perturbed() under vmap: validation skips tracers, the arithmetic is traced.
    plant_m_b = jax.vmap(lambda d: jc.physics.perturbed(jc.TABLE_2, m_b=d).m_b)(
        jnp.array([-20.0, 20.0])
    )
    np.testing.assert_array_equal(plant_m_b, [28.0, 68.0])


def test_params_gradient():
    """d/dm_b of M11 = m_b l² + J_b is l²: the parameters are differentiable leaves."""
    grads = jax.grad(
        lambda p: jc.physics.conventional_terms(jnp.zeros(2), jnp.zeros(2), p)[0][0, 0]
    )(jc.sim.cast_floats(jc.TABLE_2, jnp.float64))
    assert float(grads.m_b) == pytest.approx(0.09)
    assert float(grads.J_b) == pytest.approx(1.0)
    assert float(grads.m_w) == 0.0


@pytest.mark.parametrize("field", ["slope", "lean"])
@pytest.mark.parametrize("value", [np.pi / 2, -np.pi / 2, 2.0, np.inf, np.nan])
def test_angles_out_of_range_rejected(field, value):
    """A slope or lean must be a finite angle with |x| < pi/2 (a wall is not a ramp)."""
    with pytest.raises(ValueError, match=names("PhysicalParams", field)):
        jc.PhysicalParams(**{field: value})
    jc.PhysicalParams(**{field: 1.5})  # just inside


@settings(max_examples=200, deadline=None)
@given(
    st.sampled_from(["slope", "lean"]),
    st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=4), st.booleans()),
)
def test_any_angle_value_is_taken_or_refused_naming_the_field(field, value):
    try:
        params = jc.PhysicalParams(**{field: value})
    except ValueError as exc:
        assert f"PhysicalParams.{field}" in str(exc)
        return
    assert isinstance(value, float) and abs(value) < np.pi / 2
    assert getattr(params, field) == value
