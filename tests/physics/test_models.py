"""The closed-form EOM (Section 3.1, Appendix A) against independent references.

- Euler–Lagrange by autodiff of the paper's T and U (`jaxchair.lagrangian_terms`).
- The paper's T and U themselves against first-principles kinematics (CoG positions).
- `forward_dynamics` against a dense solve; the closed-form inverses against LAPACK.

All at random states *and* random physical parameters (nonzero b and J_b, so that every
term of Appendix A matters), in float64.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

import jaxchair as jc
from jaxchair._xla.linalg import (
    symmetric_inverse_2x2,
    symmetric_inverse_3x3,
    symmetric_solve_2x2,
    symmetric_solve_3x3,
)
from jaxchair._xla.products import known_zero

from ..helpers import random_params, random_states

MODEL_NAMES = ["conventional", "pendulum"]
N_SAMPLES = 32
RTOL = 1e-10


def assert_close_per_sample(actual, expected, rtol=RTOL, name=""):
    """|actual − expected| ≤ rtol · max|expected| for each sample (leading axis)."""
    actual, expected = np.asarray(actual), np.asarray(expected)
    assert actual.shape == expected.shape, name
    flat_a = actual.reshape(actual.shape[0], -1)
    flat_e = expected.reshape(expected.shape[0], -1)
    scale = np.max(np.abs(flat_e), axis=1, keepdims=True)
    assert np.all(scale > 0), name
    err = np.abs(flat_a - flat_e) / scale
    assert np.max(err) <= rtol, f"{name}: max scaled error {np.max(err):.3e} > {rtol:.0e}"


def batch(model, seed):
    rng = np.random.default_rng(seed)
    params = random_params(rng, N_SAMPLES, world=True)
    q, dq = random_states(rng, model.n_dof, N_SAMPLES)
    tau = rng.normal(0.0, 50.0, size=(N_SAMPLES, model.n_inputs))
    return params, jnp.asarray(q), jnp.asarray(dq), jnp.asarray(tau)


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_lagrangian_matches_closed_form(name):
    model = jc.get_model(name)
    params, q, dq, _ = batch(model, seed=0)

    @jax.jit
    @jax.vmap
    def both(q, dq, p):
        return model.dynamics_terms(q, dq, p), jc.physics.lagrangian_terms(model, q, dq, p)

    (mass, coriolis, gravity), (mass_el, coriolis_el, gravity_el) = both(q, dq, params)
    assert mass.shape == (N_SAMPLES, model.n_dof, model.n_dof)
    assert coriolis.shape == gravity.shape == (N_SAMPLES, model.n_dof)
    assert_close_per_sample(mass, mass_el, name="M")
    assert_close_per_sample(coriolis, coriolis_el, name="H")
    assert_close_per_sample(gravity, gravity_el, name="G")
    # The random states really exercise H (rates are O(1)): it is not trivially ~0.
    assert np.median(np.max(np.abs(np.asarray(coriolis_el)), axis=1)) > 1e-2


@pytest.mark.slow
@pytest.mark.parametrize("name", MODEL_NAMES)
def test_lagrangian_detects_a_wrong_term(name):
    """The comparison above is sharp: a 1e-6 change of one parameter in one place shows."""
    model = jc.get_model(name)
    params, q, dq, _ = batch(model, seed=1)
    wrong = params.replace(b=params.b * (1 + 1e-6), l=params.l * (1 + 1e-6))

    @jax.jit
    @jax.vmap
    def both(q, dq, p, p_wrong):
        return model.dynamics_terms(q, dq, p)[0], jc.physics.lagrangian_terms(
            model, q, dq, p_wrong
        )[0]

    mass, mass_wrong = both(q, dq, params, wrong)
    with pytest.raises(AssertionError):
        assert_close_per_sample(mass, mass_wrong, name="M")


# --- the paper's T, U from first principles ------------------------------------------


def cog_positions(name, q, p):
    """Planar positions (x, y) of each body's CoG and its absolute angle, written from
    SPEC's world-frame conventions ("Beyond the paper"), not from the library.

    Wheel centre O at r θ_w (cos α, sin α) (rolling without slip up a slope α), body CoG at
    O + l (sin(θ_b + δ), cos(θ_b + δ)) (the seat above the axle, the rider leaning by δ),
    pendulum joint P at O + b (sin θ_b, cos θ_b) and pendulum CoG at
    P − l' (sin(θ_b + θ_p), cos(θ_b + θ_p)) (θ_p measured from link OP).
    """
    theta_b, theta_w = q[0], q[1]
    x_o, y_o = p.r * theta_w * jnp.cos(p.slope), p.r * theta_w * jnp.sin(p.slope)
    seat = theta_b + p.lean
    bodies = {
        "wheel": (x_o, y_o, theta_w),
        "body": (x_o + p.l * jnp.sin(seat), y_o + p.l * jnp.cos(seat), theta_b),
    }
    if name == "pendulum":
        phi = theta_b + q[2]
        x_p = x_o + p.b * jnp.sin(theta_b) - p.l_p * jnp.sin(phi)
        y_p = y_o + p.b * jnp.cos(theta_b) - p.l_p * jnp.cos(phi)
        bodies["pendulum"] = (x_p, y_p, phi)
    return bodies


def kinematic_energies(name, q, dq, p):
    masses = {"wheel": (p.m_w, p.J_w, 2), "body": (p.m_b, p.J_b, 1), "pendulum": (p.m_p, p.J_p, 1)}
    pos, vel = jax.jvp(lambda q_: cog_positions(name, q_, p), (q,), (dq,))
    kinetic, potential = 0.0, 0.0
    for body, (_, y, _) in pos.items():
        m, inertia, count = masses[body]
        vx, vy, omega = vel[body]
        kinetic += count * (0.5 * m * (vx**2 + vy**2) + 0.5 * inertia * omega**2)
        potential += count * m * p.g * y
    return kinetic, potential


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_energies_match_kinematics(name):
    model = jc.get_model(name)
    params, q, dq, _ = batch(model, seed=2)

    @jax.jit
    @jax.vmap
    def energies(q, dq, p):
        return (
            model.kinetic_energy(q, dq, p),
            model.potential_energy(q, p),
            *kinematic_energies(name, q, dq, p),
        )

    kinetic, potential, kinetic_ref, potential_ref = energies(q, dq, params)
    np.testing.assert_allclose(kinetic, kinetic_ref, rtol=1e-12)
    scale = np.asarray(params.g * (params.m_b * params.l + params.m_p * (params.b + params.l_p)))
    np.testing.assert_allclose(potential, potential_ref, rtol=0, atol=1e-12 * np.max(scale))
    assert np.all(np.asarray(kinetic) > 0)


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_table_2_terms_at_rest(name):
    """A hand check at Table 2, upright, at rest: M, H, G from the printed formulas."""
    model = jc.get_model(name)
    p = jc.TABLE_2
    q = jnp.zeros(model.n_dof).at[0].set(0.3)
    mass, coriolis, gravity = model.dynamics_terms(q, jnp.zeros(model.n_dof), p)
    s, c = np.sin(0.3), np.cos(0.3)
    np.testing.assert_allclose(coriolis, 0.0, atol=0)
    if name == "conventional":
        expected_m = [[48 * 0.09, 48 * 0.26 * 0.3 * c], [48 * 0.26 * 0.3 * c, 80 * 0.26**2 + 1.28]]
        expected_g = [-48 * 9.81 * 0.3 * s, 0.0]
    else:
        m_p, lp = 15.45, 0.2  # b = 0, J_b = 0 in Table 2
        m12 = 48 * 0.26 * 0.3 * c - m_p * 0.26 * lp * c
        m13 = m_p * lp**2 + 0.19
        m23 = -m_p * 0.26 * lp * c
        expected_m = [
            [48 * 0.09 + m_p * lp**2 + 0.19, m12, m13],
            [m12, (48 + m_p + 32) * 0.26**2 + 1.28, m23],
            [m13, m23, m_p * lp**2 + 0.19],
        ]
        expected_g = [-48 * 9.81 * 0.3 * s + m_p * 9.81 * lp * s, 0.0, m_p * 9.81 * lp * s]
    np.testing.assert_allclose(mass, expected_m, rtol=1e-14)
    np.testing.assert_allclose(gravity, expected_g, rtol=1e-14)


# --- mass matrix, generalized force, forward dynamics ---------------------------------


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_mass_matrix_symmetric_positive_definite(name):
    model = jc.get_model(name)
    params, q, dq, _ = batch(model, seed=3)
    mass = np.asarray(jax.vmap(lambda q, dq, p: model.dynamics_terms(q, dq, p)[0])(q, dq, params))
    np.testing.assert_array_equal(mass, np.swapaxes(mass, 1, 2))
    eig = np.linalg.eigvalsh(mass)
    assert np.all(eig > 0), eig.min()
    # Independent of q̇.
    mass_other = jax.vmap(lambda q, dq, p: model.dynamics_terms(q, 5 * dq + 1, p)[0])(q, dq, params)
    np.testing.assert_array_equal(mass, mass_other)


@pytest.mark.parametrize("name", MODEL_NAMES)
@pytest.mark.parametrize("motor_reaction", [False, True])
def test_generalized_force(name, motor_reaction):
    model = jc.get_model(name, motor_reaction=motor_reaction)
    assert model.motor_reaction is motor_reaction
    assert (model.n_dof, model.n_inputs) == ((2, 1) if name == "conventional" else (3, 2))
    tau = jnp.array([7.5, -2.25])[: model.n_inputs]
    force = np.asarray(model.generalized_force(tau, jc.TABLE_2))
    body = -7.5 if motor_reaction else 0.0
    expected = [body, 7.5] if name == "conventional" else [body, 7.5, -2.25]
    np.testing.assert_array_equal(force, expected)


@pytest.mark.slow
@pytest.mark.parametrize("name", MODEL_NAMES)
@pytest.mark.parametrize("motor_reaction", [False, True])
def test_forward_dynamics_matches_solve(name, motor_reaction):
    model = jc.get_model(name, motor_reaction=motor_reaction)
    params, q, dq, tau = batch(model, seed=4)

    @jax.jit
    @jax.vmap
    def both(q, dq, tau, p):
        state = jc.ChairState(q=q, dq=dq)
        mass, coriolis, gravity = jc.physics.lagrangian_terms(model, q, dq, p)
        tau_w = tau[0]
        force = jnp.concatenate(
            [jnp.stack([-tau_w if motor_reaction else 0.0 * tau_w, tau_w]), tau[1:]]
        )
        return (
            jc.physics.forward_dynamics(model, state, tau, p),
            jnp.linalg.solve(mass, force - coriolis - gravity),
        )

    ddq, ddq_ref = both(q, dq, tau, params)
    assert_close_per_sample(ddq, ddq_ref, rtol=1e-9, name="q̈")


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_motor_reaction_adds_body_torque(name):
    """Motor reaction changes q̈ by exactly M⁻¹ [−τ_w, 0(, 0)]."""
    plain, reaction = jc.get_model(name), jc.get_model(name, motor_reaction=True)
    params, q, dq, tau = batch(plain, seed=5)

    @jax.vmap
    def delta(q, dq, tau, p):
        state = jc.ChairState(q=q, dq=dq)
        mass = plain.dynamics_terms(q, dq, p)[0]
        diff = jc.physics.forward_dynamics(reaction, state, tau, p) - jc.physics.forward_dynamics(
            plain, state, tau, p
        )
        unit = jnp.zeros(plain.n_dof).at[0].set(-tau[0])
        return diff, jnp.linalg.solve(mass, unit)

    diff, expected = delta(q, dq, tau, params)
    assert_close_per_sample(diff, expected, rtol=1e-9, name="Δq̈")


# --- closed-form small inverses -------------------------------------------------------


def symmetric_inverse(mats):
    """The closed-form inverse of a batch of symmetric 2×2 / 3×3 matrices, as matrices."""
    n = mats.shape[-1]
    if n == 2:
        i11, i12, i22 = symmetric_inverse_2x2(mats[:, 0, 0], mats[:, 0, 1], mats[:, 1, 1])
        rows = [[i11, i12], [i12, i22]]
    else:
        m = mats
        i11, i12, i13, i22, i23, i33 = symmetric_inverse_3x3(
            m[:, 0, 0], m[:, 0, 1], m[:, 0, 2], m[:, 1, 1], m[:, 1, 2], m[:, 2, 2]
        )
        rows = [[i11, i12, i13], [i12, i22, i23], [i13, i23, i33]]
    return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


@pytest.mark.parametrize("n", [2, 3])
def test_symmetric_inverse_matches_lapack(n):
    rng = np.random.default_rng(6)
    a = rng.normal(size=(64, n, n))
    mats = a @ np.swapaxes(a, 1, 2) + 0.5 * np.eye(n)  # symmetric positive definite
    inv = np.asarray(symmetric_inverse(jnp.asarray(mats)))
    ref = np.asarray(jnp.linalg.inv(jnp.asarray(mats)))
    np.testing.assert_allclose(inv, ref, rtol=1e-9, atol=1e-11)
    np.testing.assert_allclose(mats @ inv, np.broadcast_to(np.eye(n), mats.shape), atol=1e-10)


@pytest.mark.parametrize("n", [2, 3])
def test_symmetric_solve_matches_scipy(n):
    rng = np.random.default_rng(8)
    a = rng.normal(size=(64, n, n))
    mats = a @ np.swapaxes(a, 1, 2) + 0.5 * np.eye(n)
    f = rng.normal(size=(64, n))
    upper = [mats[:, i, j] for i in range(n) for j in range(i, n)]
    solve = symmetric_solve_2x2 if n == 2 else symmetric_solve_3x3
    x = np.stack(solve(*upper, *f.T), axis=-1)
    ref = np.stack([scipy.linalg.solve(m, v, assume_a="sym") for m, v in zip(mats, f, strict=True)])
    np.testing.assert_allclose(x, ref, rtol=1e-9, atol=1e-11)


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_symmetric_inverse_of_mass_matrices(name):
    model = jc.get_model(name)
    params, q, dq, _ = batch(model, seed=7)
    mass = jax.vmap(lambda q, dq, p: model.dynamics_terms(q, dq, p)[0])(q, dq, params)
    assert_close_per_sample(symmetric_inverse(mass), jnp.linalg.inv(mass), rtol=1e-10, name="M⁻¹")


def test_model_registry():
    assert set(jc.physics.MODELS) == {"conventional", "pendulum"}
    for name in jc.physics.MODELS:
        assert jc.get_model(name).name == name
    with pytest.raises(ValueError, match="tricycle"):
        jc.get_model("tricycle")


# --- terms of a parameter that is zero are left out at trace time -------------------------


@pytest.mark.parametrize(
    ("value", "expected"),
    [
        (0.0, True),
        (0, True),
        (-0.0, True),
        (np.float32(0.0), True),
        (np.asarray(0.0), True),
        (1e-300, False),
        (np.zeros(3), False),  # not a scalar
        (jnp.asarray(0.0), False),  # a JAX array may be a tracer: never assumed zero
    ],
)
def test_known_zero(value, expected):
    assert known_zero(value) is expected


def _count_multiplies(fn, *args) -> int:
    return sum(eqn.primitive.name == "mul" for eqn in jax.make_jaxpr(fn)(*args).eqns)


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_zero_parameters_drop_terms_not_dynamics(name):
    """Table 2's b = b_w = b_p = 0 as concrete scalars (`cast_floats`): their terms are left
    out, and q̈ is the same as with the parameters traced, which keeps every term."""
    model = jc.get_model(name)
    rng = np.random.default_rng(7)
    q, dq = (jnp.asarray(v) for v in random_states(rng, model.n_dof, N_SAMPLES))
    tau = jnp.asarray(rng.normal(0.0, 50.0, size=(N_SAMPLES, model.n_inputs)))
    table_2 = jc.sim.cast_floats(jc.TABLE_2, jnp.float64)
    assert known_zero(table_2.b) and known_zero(table_2.b_w) and known_zero(table_2.b_p)

    def closed_over(params):  # the parameters stay concrete: zero terms are dropped
        return lambda q, dq, tau: model.acceleration(q, dq, tau, params)

    def traced(q, dq, tau, p):  # p is traced inside jit: every term is kept
        return model.acceleration(q, dq, tau, p)

    dropped = jax.jit(jax.vmap(closed_over(table_2)))(q, dq, tau)
    kept = jax.jit(jax.vmap(traced, in_axes=(0, 0, 0, None)))(q, dq, tau, table_2)
    assert_close_per_sample(dropped, kept, rtol=1e-14, name="q̈")

    # The same concrete parameters with b, b_w, b_p nonzero keep more multiplies.
    offset = jc.sim.cast_floats(jc.TABLE_2.replace(b=0.1, b_w=0.2, b_p=0.1), jnp.float64)
    one = (q[0], dq[0], tau[0])
    n_zero = _count_multiplies(closed_over(table_2), *one)
    n_nonzero = _count_multiplies(closed_over(offset), *one)
    assert n_zero < n_nonzero

    # Left-out terms keep the caller's dtype: float32 in, float32 out.
    table_2_f32 = jc.sim.cast_floats(jc.TABLE_2, jnp.float32)
    q32, dq32, tau32 = (jnp.asarray(v[0], jnp.float32) for v in (q, dq, tau))
    assert model.acceleration(q32, dq32, tau32, table_2_f32).dtype == jnp.float32
    assert model.friction_force(dq32, table_2_f32).dtype == jnp.float32
