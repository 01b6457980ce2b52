"""The diffrax peer: the library's vector field and controller, integrated by diffrax.

What a JAX user would write with the ODE library instead of jaxchair's engine, with the
engine's own vector field: the plant is a `diffrax.ODETerm` of `plant_step`'s field (the
model's sines and cosines behind the step's fusion barrier, then `model.acceleration`,
Eq. 7), each step one `diffrax.diffeqsolve` over one step of the held torques (zero-order
hold; the controller, `Controller.control`, at the start of every `control_every`-th
step), with classical RK4 defined through diffrax's Butcher tableau machinery
(`classical_rk4`: diffrax ships no classical RK4), `ConstantStepSize`. The metrics are the
library's (`jaxchair.sim._metrics`), the loop a `lax.fori_loop` over steps of a `jax.vmap`
over scenarios, jitted, the scenarios sharded over the local devices as the engine's are.
So the comparison is of the integrator machinery, not of XLA's fusion decisions: without
the barrier the same field runs several times slower (docs/benchmarks.md).

diffrax is imported only inside these functions, so the bench reports the peer as skipped
where it is missing.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, ClassVar  # ClassVar at module level: dataclasses look it up here

import jax
import jax.numpy as jnp
import numpy as np

from jaxchair.bench._numpy import PAIRINGS
from jaxchair.sim import METRIC_NAMES, SimConfig

# diffrax's `t1 - t0` is the step it takes: a hold interval written [t, t + dt] at t ≈ 10 s
# would step by dt to within the rounding of t (~1e-12 relative), so each interval is
# integrated over [0, dt] instead; the plant does not read the clock (the torques are held).
_T0 = 0.0


@functools.cache
def classical_rk4() -> Any:
    """Classical RK4 as a diffrax explicit Runge-Kutta solver (`AbstractERK` with its
    Butcher tableau; no embedded error estimate, so for constant steps only)."""
    import diffrax

    class ClassicalRK4(diffrax.AbstractERK):
        """The classical fourth-order Runge-Kutta method, 4 stages."""

        tableau: ClassVar[diffrax.ButcherTableau] = diffrax.ButcherTableau(
            c=np.array([0.5, 0.5, 1.0]),
            b_sol=np.array([1 / 6, 1 / 3, 1 / 3, 1 / 6]),
            b_error=np.zeros(4),
            a_lower=(np.array([0.5]), np.array([0.0, 0.5]), np.array([0.0, 0.0, 1.0])),
        )
        interpolation_cls: ClassVar[Callable[..., Any]] = (
            diffrax.ThirdOrderHermitePolynomialInterpolation.from_k
        )

        def order(self, terms: Any) -> int:
            del terms
            return 4

    return ClassicalRK4()


@functools.lru_cache(maxsize=8)  # one jitted function, so its compiled shapes are reused
def diffrax_rollout(
    controller: str = "qsmc", config: SimConfig = SimConfig(), dtype: Any = jnp.float64
) -> Callable[..., Any]:
    """`run(theta_b0, delta_m_b, omega_d, n_steps) -> Metrics`, jitted: `n_steps` steps of
    a batch of scenarios (1-D arrays; `n_steps` is traced, so one compile per batch shape).

    Arguments:
    - `controller`: `"qsmc"` (pendulum model) or `"hsmc"` (conventional model), the
      paper's gains, Table 2 for the controller and Δm_b added to the plant's m_b.
    - `config`: step, control period and thresholds (its `T` is not used: `n_steps` is).
    - `dtype`: the computation's float dtype.
    """
    import diffrax

    from jaxchair._xla.barriers import fusion_barrier
    from jaxchair.control import get_controller
    from jaxchair.physics import ChairState, get_model
    from jaxchair.sim import make_scenario, metrics_finalize, metrics_init, metrics_update

    model, ctrl = get_model(PAIRINGS[controller]), get_controller(controller)
    gains = ctrl.default_gains
    solver = classical_rk4()

    def plant(_t: Any, y: Any, args: Any) -> Any:
        torques, params, barrier = args
        trig = fusion_barrier(barrier, model.trig, y.q)
        return ChairState(q=y.dq, dq=model.acceleration(y.q, y.dq, torques, params, trig))

    term = diffrax.ODETerm(plant)
    dt, every = config.dt, config.control_every

    def init(theta_b0: Any, delta_m_b: Any, omega_d: Any) -> tuple[Any, Any]:
        s = make_scenario(model, theta_b0, omega_d, delta_m_b, dtype=dtype)
        zero = jnp.zeros_like(s.initial.q[0])
        torques, diagnostics = ctrl.control(s.initial, zero, s.reference, s.nominal, gains)
        return s, (s.initial, metrics_init(s.initial, config), torques, diagnostics)

    def step(k: Any, carry: Any, s: Any) -> Any:
        state, acc, torques, diagnostics = carry
        t = k.astype(dtype) * jnp.asarray(dt, dtype)

        def control() -> Any:
            return ctrl.control(state, t, s.reference, s.nominal, gains)

        if every == 1:
            torques, diagnostics = control()
        else:
            torques, diagnostics = jax.lax.cond(
                k % every == 0, control, lambda: (torques, diagnostics)
            )
        sol = diffrax.diffeqsolve(
            term,
            solver,
            t0=jnp.asarray(_T0, dtype),
            t1=jnp.asarray(_T0 + dt, dtype),
            dt0=jnp.asarray(dt, dtype),
            y0=state,
            # The barrier's predicate must be unbatched and not a constant: the step counter.
            args=(torques, _python_constants(s.plant), k >= 0),
            max_steps=1,
            throw=False,  # a diverging run is the metrics' to flag, not an error
        )
        next_state = jax.tree_util.tree_map(lambda y: y[-1], sol.ys)
        new_acc, keep = metrics_update(
            acc, t, state, torques, diagnostics, next_state, s.reference.omega_d, config
        )
        frozen = jax.tree_util.tree_map(
            lambda new, old: jnp.where(keep & acc.alive, new, old), next_state, state
        )
        return frozen, new_acc, torques, diagnostics

    @jax.jit
    def run(theta_b0: Any, delta_m_b: Any, omega_d: Any, n_steps: Any) -> Any:
        scenarios, carry = jax.vmap(init)(theta_b0, delta_m_b, omega_d)
        batched = jax.vmap(step, in_axes=(None, 0, 0))
        carry = jax.lax.fori_loop(0, n_steps, lambda k, c: batched(k, c, scenarios), carry)
        state, acc = carry[0], carry[1]
        return jax.vmap(lambda a, x, w: metrics_finalize(a, x, w, config))(
            acc, state, scenarios.reference.omega_d
        )

    return run


def _python_constants(tree: Any) -> Any:
    """NumPy scalars as Python floats: diffrax's `filter_jit` hashes non-JAX leaves, and the
    model still sees Table 2's zeros (b, b_w, b_p) as known zeros and leaves their terms out,
    as in the engine; a batched parameter (m_b with Δm_b) stays a tracer."""
    return jax.tree_util.tree_map(
        lambda v: float(v) if isinstance(v, (np.ndarray, np.generic)) else v, tree
    )


def diffrax_runner(
    theta_b0: Any,
    delta_m_b: Any,
    omega_d: Any,
    *,
    controller: str = "qsmc",
    config: SimConfig = SimConfig(),
    dtype: Any = jnp.float64,
) -> tuple[Callable[[int], dict[str, np.ndarray]], int]:
    """The inputs of a batch on the devices (sharded over the local ones where the batch
    divides evenly), and its rollout; returns `(run, devices)`: `run(n_steps)` gives SPEC's
    metrics, name -> array, after `n_steps` steps (the first call of a batch shape
    compiles), `devices` how many it is sharded over."""
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    inputs = np.broadcast_arrays(
        *(np.atleast_1d(np.asarray(v, np.dtype(dtype))) for v in (theta_b0, delta_m_b, omega_d))
    )
    devices = jax.local_devices()
    if inputs[0].shape[0] % len(devices):
        devices = devices[:1]
    sharding = NamedSharding(Mesh(np.array(devices), ("batch",)), PartitionSpec("batch"))
    on_device = [jax.device_put(np.ascontiguousarray(v), sharding) for v in inputs]
    rollout = diffrax_rollout(controller, config, dtype)

    def run(n_steps: int) -> dict[str, np.ndarray]:
        metrics = jax.block_until_ready(rollout(*on_device, jnp.int32(n_steps)))
        return {name: np.asarray(getattr(metrics, name)) for name in METRIC_NAMES}

    return run, len(devices)
