"""A plain-NumPy baseline: what a careful Python user would write instead of jaxchair.

The same equations as the library (Appendix A's closed-form M, H, G of the pendulum model,
QSMC's Eqs. 5, 22, 23 with the 2×2 solve and M̂⁻¹ elements of the nominal model; Section
3.1 and HSMC's Eqs. 10-17 for the conventional chair), the same fixed-step RK4 with the
torques held over each step (zero-order hold), and the same metrics-only accumulation as
`jaxchair.sim._metrics` (in `_numpy_metrics`: alive masking, freezing at the fall, the
finite-sample rule). One step is the library's: controller, RK4 plant step, metrics update.

It is vectorized over scenarios as a structure of arrays: one 1-D array per state
component and per varying parameter, closed-form inverses and solves, no Python loop over scenarios
(the loop over time steps is Python). The dtype of the inputs is kept: float32 inputs give
a float32 computation. Used by `jaxchair bench` as the baseline and as an independent
check of the engine's numbers; the time-step hook (`integrator`) lets the same controller
and metrics drive a per-scenario `scipy.integrate.solve_ivp` loop.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from jaxchair.bench._numpy_metrics import State, metrics_finalize, metrics_init, metrics_update
from jaxchair.control.hsmc import HSMCGains
from jaxchair.control.qsmc import QSMCGains
from jaxchair.physics import PARAM_NAMES, TABLE_2
from jaxchair.sim import SimConfig

Integrator = Callable[..., State]

PAIRINGS = {"qsmc": "pendulum", "hsmc": "conventional"}
_GAINS = {"qsmc": QSMCGains, "hsmc": HSMCGains}


def controller_gains(controller: str, gains: dict[str, float] | None, dtype: Any) -> dict:
    """The paper's gains of `controller` with the `gains` overrides, as `dtype` scalars."""
    values = {f.name: float(f.default) for f in dataclasses.fields(_GAINS[controller])}
    values.update(gains or {})
    return {k: np.asarray(v, dtype=dtype) for k, v in values.items()}


class Params:
    """Physical parameters as dtype scalars or 1-D arrays (one per scenario)."""

    def __init__(self, values: dict[str, Any], dtype: Any) -> None:
        for name in PARAM_NAMES:
            setattr(self, name, np.asarray(values[name], dtype=dtype))


# -- models: coefficients computed once per run, then the per-stage closed forms -----------


class PendulumCoeffs:
    """Products of parameters that appear in Appendix A's M, H, G (precomputed once)."""

    n_dof = 3

    def __init__(self, p: Params) -> None:
        self.m11 = p.m_b * p.l**2 + p.m_p * p.b**2 + p.m_p * p.l_p**2 + p.J_b + p.J_p
        self.m11_p = 2 * p.m_p * p.b * p.l_p  # m11 = m11 − m11_p cos θ_p
        self.m12_b = p.m_b * p.r * p.l + p.m_p * p.r * p.b  # × cos θ_b
        self.m12_bp = p.m_p * p.r * p.l_p  # × cos(θ_b + θ_p); also −m23
        self.m13 = p.m_p * p.l_p**2 + p.J_p  # also m33
        self.m13_p = p.m_p * p.b * p.l_p  # m13 = m13 − m13_p cos θ_p
        self.m22 = (p.m_b + p.m_p + 2 * p.m_w) * p.r**2 + 2 * p.J_w
        self.h2_b = (p.m_b * p.l + p.m_p * p.b) * p.r  # H2 = −h2_b θ̇_b² sin θ_b + …
        self.g1_b = p.m_b * p.g * p.l + p.m_p * p.g * p.b  # G1 = −g1_b sin θ_b + g_bp sin(θ_b+θ_p)
        self.g_bp = p.m_p * p.g * p.l_p

    def terms(self, q: Sequence[Any], dq: Sequence[Any], xp: Any = np):
        """Upper triangle of M (m11, m12, m13, m22, m23, m33), H and G (None = 0).

        `xp` supplies sin/cos: `numpy` for arrays, `math` for Python floats.
        """
        sin_b, cos_b = xp.sin(q[0]), xp.cos(q[0])
        sin_p, cos_p = xp.sin(q[2]), xp.cos(q[2])
        sin_bp = sin_b * cos_p + cos_b * sin_p  # angle-sum identities, as the library
        cos_bp = cos_b * cos_p - sin_b * sin_p
        db, dp = dq[0], dq[2]
        # m11_p and m13_p are multiples of the joint offset b, zero in Table 2: their terms
        # are then skipped, as the library leaves them out at trace time.
        offset = bool(np.any(self.m13_p != 0))
        m11 = self.m11 - self.m11_p * cos_p if offset else self.m11
        m12 = self.m12_b * cos_b - self.m12_bp * cos_bp
        m13 = self.m13 - self.m13_p * cos_p if offset else self.m13
        m23 = -self.m12_bp * cos_bp
        h = (
            self.m13_p * (dp**2 + 2 * db * dp) * sin_p if offset else None,
            -self.h2_b * db**2 * sin_b + self.m12_bp * (db + dp) ** 2 * sin_bp,
            -self.m13_p * db**2 * sin_p if offset else None,
        )
        g = (-self.g1_b * sin_b + self.g_bp * sin_bp, None, self.g_bp * sin_bp)
        return (m11, m12, m13, self.m22, m23, self.m13), h, g


def inverse_sym3(m11, m12, m13, m22, m23, m33):
    """Inverse of a symmetric 3×3 matrix by its adjugate: the upper triangle and det."""
    co11 = m22 * m33 - m23 * m23
    co12 = -(m12 * m33 - m23 * m13)
    co13 = m12 * m23 - m22 * m13
    det = m11 * co11 + m12 * co12 + m13 * co13
    inv_det = 1 / det
    return (
        co11 * inv_det,
        co12 * inv_det,
        co13 * inv_det,
        (m11 * m33 - m13 * m13) * inv_det,
        -(m11 * m23 - m13 * m12) * inv_det,
        (m11 * m22 - m12 * m12) * inv_det,
    )


def solve_sym3(m11, m12, m13, m22, m23, m33, f1, f2, f3):
    """x with the symmetric M x = f by Cramer's rule (adj(M) f / det), as the library
    (plain arithmetic: the numba kernel compiles it for scalars)."""
    co11 = m22 * m33 - m23 * m23
    co12 = m13 * m23 - m12 * m33
    co13 = m12 * m23 - m13 * m22
    co22 = m11 * m33 - m13 * m13
    co23 = m12 * m13 - m11 * m23
    co33 = m11 * m22 - m12 * m12
    det = m11 * co11 + m12 * co12 + m13 * co13
    return (
        (co11 * f1 + co12 * f2 + co13 * f3) / det,
        (co12 * f1 + co22 * f2 + co23 * f3) / det,
        (co13 * f1 + co23 * f2 + co33 * f3) / det,
    )


class ConventionalCoeffs:
    """Products of parameters in Section 3.1's M, H, G (precomputed once)."""

    n_dof = 2

    def __init__(self, p: Params) -> None:
        self.m11 = p.m_b * p.l**2 + p.J_b
        self.m12_b = p.m_b * p.r * p.l
        self.m22 = (2 * p.m_w + p.m_b) * p.r**2 + 2 * p.J_w
        self.g1_b = p.m_b * p.g * p.l

    def terms(self, q: Sequence[Any], dq: Sequence[Any], xp: Any = np):
        """M's (m11, m12, m22), H and G (None = 0); `xp` supplies sin/cos."""
        sin_b, cos_b = xp.sin(q[0]), xp.cos(q[0])
        m12 = self.m12_b * cos_b
        return (
            (self.m11, m12, self.m22),
            (None, -self.m12_b * dq[0] ** 2 * sin_b),
            (
                -self.g1_b * sin_b,
                None,
            ),
        )


def inverse_sym2(m11, m12, m22):
    """Inverse of a symmetric 2×2 matrix: (inv11, inv12, inv22)."""
    inv_det = 1 / (m11 * m22 - m12 * m12)
    return m22 * inv_det, -m12 * inv_det, m11 * inv_det


def solve_sym2(m11, m12, m22, f1, f2):
    """x with [[m11, m12], [m12, m22]] x = f by Cramer's rule, as the library."""
    det = m11 * m22 - m12 * m12
    return (m22 * f1 - m12 * f2) / det, (m11 * f2 - m12 * f1) / det


def _sum_terms(*terms):
    """Sum of optional (None = 0) entries."""
    present = [t for t in terms if t is not None]
    out = present[0]
    for t in present[1:]:
        out = out + t
    return out


def _neg_sum(first, *terms):
    """first − Σ terms, skipping None (= 0) entries: the library's Q − H − G, in that order
    (0 − x is −x exactly, so a zero Q entry is skipped too)."""
    out = first
    for t in terms:
        if t is not None:
            out = -t if out is None else out - t
    return out


def accelerations(
    coeffs: Any,
    q: Sequence[Any],
    dq: Sequence[Any],
    torques: Sequence[Any],
    motor_reaction: bool,
    xp: Any = np,
) -> list[Any]:
    """q̈ = M⁻¹ (Q − H − G) (Eq. 7) by Cramer's rule (arrays or, with `xp=math`, Python
    floats)."""
    mass, h, g = coeffs.terms(q, dq, xp)
    tau_w = torques[0]
    body = -tau_w if motor_reaction else None  # Q_1 = 0 (the paper) or −τ_w
    if coeffs.n_dof == 3:
        q_force = (body, tau_w, torques[1])
        f = [_neg_sum(q_force[i], h[i], g[i]) for i in range(3)]
        return list(solve_sym3(*mass, *f))
    q_force = (body, tau_w)
    f = [_neg_sum(q_force[i], h[i], g[i]) for i in range(2)]
    return list(solve_sym2(*mass, *f))


def pendulum_terms_numpy(q: np.ndarray, dq: np.ndarray, params: dict[str, Any], dtype=None):
    """Full M (3×3), H, G of Appendix A for one or a batch of states (last axis = dof).

    For tests: compared with `jaxchair.pendulum_terms`.
    """
    q, dq = np.asarray(q, dtype=dtype), np.asarray(dq, dtype=dtype)
    c = PendulumCoeffs(Params(params, q.dtype))
    (m11, m12, m13, m22, m23, m33), h, g = c.terms(np.moveaxis(q, -1, 0), np.moveaxis(dq, -1, 0))
    zero = np.zeros_like(q[..., 0])
    full = [[m11, m12, m13], [m12, m22, m23], [m13, m23, m33]]
    mass = np.stack([np.stack([zero + x for x in row], -1) for row in full], -2)

    def full_vector(v):
        return np.stack([zero if x is None else zero + x for x in v], -1)

    return mass, full_vector(h), full_vector(g)


# -- controllers ---------------------------------------------------------------------------


def qsmc_control(coeffs: PendulumCoeffs, x: State, t, omega, gains):
    """QSMC (Eqs. 5, 22, 23) on the nominal model: torques (τ_w, τ_p) and the 2×2 det."""
    q, dq = x[:3], x[3:]
    e1, e2 = q[0], dq[0]  # θ_bd = θ̇_bd = 0
    e3, e4 = q[1] - omega * t, dq[1] - omega  # θ_wd = ω_d t, θ̇_wd = ω_d
    mass, h, g = coeffs.terms(q, dq)
    i11, i12, i13, i22, i23, _ = inverse_sym3(*mass)
    hg = [_sum_terms(h[i], g[i]) for i in range(3)]
    s1 = gains["c1"] * e1 + e2
    s2 = gains["c2"] * e3 + e4
    f1 = (
        -gains["rho1"] * s1 / (np.abs(s1) + gains["eps1"])
        - gains["c1"] * e2
        + (i11 * hg[0] + i12 * hg[1] + i13 * hg[2])
    )
    f2 = (
        -gains["rho2"] * s2 / (np.abs(s2) + gains["eps2"])
        - gains["c2"] * e4
        + (i12 * hg[0] + i22 * hg[1] + i23 * hg[2])
    )
    # [[M⁻¹12, M⁻¹13], [M⁻¹22, M⁻¹23]] [τ_w, τ_p]ᵀ = [F1, F2]ᵀ, zero torques where singular.
    a11, a12, a21, a22 = i12, i13, i22, i23
    det = a11 * a22 - a12 * a21
    singular = det == 0
    safe = np.where(singular, 1, det)
    tau_w = np.where(singular, 0, (a22 * f1 - a12 * f2) / safe)
    tau_p = np.where(singular, 0, (a11 * f2 - a21 * f1) / safe)
    return (tau_w, tau_p), det


def hsmc_control(coeffs: ConventionalCoeffs, x: State, t, omega, gains):
    """HSMC (Eqs. 5, 10, 11, 12, 17) with sign(0) = 0: torque (τ_w,) and no det."""
    q, dq = x[:2], x[2:]
    e1, e2 = q[0], dq[0]
    e3, e4 = q[1] - omega * t, dq[1] - omega
    mass, h, g = coeffs.terms(q, dq)
    i11, i12, i22 = inverse_sym2(*mass)
    hg = [_sum_terms(h[i], g[i]) for i in range(2)]
    s1 = gains["c1"] * e1 + e2
    s2 = gains["c2"] * e3 + e4
    tau_w1 = (-gains["c1"] * e2 + i11 * hg[0] + i12 * hg[1]) / i12
    tau_w2 = (-gains["c2"] * e4 + i12 * hg[0] + i22 * hg[1]) / i22
    s_s = gains["alpha"] * s1 + gains["beta"] * s2
    tau_ws = (
        -gains["k1"] * np.sign(s_s)
        - gains["k2"] * s_s
        - gains["alpha"] * i12 * tau_w2
        - gains["beta"] * i22 * tau_w1
    ) / (gains["alpha"] * i12 + gains["beta"] * i22)
    return (tau_w1 + tau_w2 + tau_ws,), None


_CONTROL = {"qsmc": qsmc_control, "hsmc": hsmc_control}
_COEFFS = {"pendulum": PendulumCoeffs, "conventional": ConventionalCoeffs}


# -- integrator ----------------------------------------------------------------------------


def rk4_step(coeffs: Any, x: State, torques, dt, motor_reaction: bool = False, **_: Any) -> State:
    """One classical RK4 step of the plant with `torques` held constant."""
    n = coeffs.n_dof

    def field(y: State) -> State:
        return list(y[n:]) + accelerations(coeffs, y[:n], y[n:], torques, motor_reaction)

    half = dt / 2
    k1 = field(x)
    k2 = field([xi + half * ki for xi, ki in zip(x, k1, strict=True)])
    k3 = field([xi + half * ki for xi, ki in zip(x, k2, strict=True)])
    k4 = field([xi + dt * ki for xi, ki in zip(x, k3, strict=True)])
    sixth = dt / 6
    return [
        xi + sixth * (a + 2 * b + 2 * c + d)
        for xi, a, b, c, d in zip(x, k1, k2, k3, k4, strict=True)
    ]


# -- the run -------------------------------------------------------------------------------


def simulate_numpy(
    theta_b0: Any,
    delta_m_b: Any = 0.0,
    omega_d: Any = 10.0,
    *,
    controller: str = "qsmc",
    config: SimConfig = SimConfig(),
    nominal: dict[str, float] | None = None,
    plant: dict[str, Any] | None = None,
    gains: dict[str, float] | None = None,
    motor_reaction: bool = False,
    dtype: Any = None,
    integrator: Integrator | None = None,
) -> dict[str, np.ndarray]:
    """Metrics-only closed-loop runs of a batch of scenarios, in NumPy.

    Arguments:
    - `theta_b0`, `delta_m_b`, `omega_d`: scenario inputs, scalars or 1-D arrays (broadcast).
    - `controller`: `"qsmc"` (pendulum model, default) or `"hsmc"` (conventional model).
    - `config`: horizon, step, control period, thresholds (as the library's `SimConfig`).
    - `nominal`: the controller's parameters (default Table 2).
    - `plant`: plant-only overrides (name -> scalar or 1-D array); m_b still gets Δm_b added.
    - `gains`: controller gains (default the paper's).
    - `motor_reaction`: SPEC's option Q = [−τ_w, τ_w(, τ_p)].
    - `dtype`: computation dtype; default the dtype of `theta_b0` if it is a floating
      array, else float64.
    - `integrator`: `fn(coeffs, x, torques, dt, motor_reaction=, t=, alive=) -> x_next`
      replacing the RK4 step (e.g. a per-scenario `solve_ivp`); default `rk4_step`.

    Returns SPEC's metrics, name -> array of shape (n_scenarios,), as `jaxchair.Metrics`.
    """
    if dtype is None:
        arr = np.asarray(theta_b0)
        dtype = arr.dtype if arr.dtype.kind == "f" else np.float64
    dtype = np.dtype(dtype)
    theta_b0, delta_m_b, omega_d = np.broadcast_arrays(
        *(np.atleast_1d(np.asarray(v, dtype=dtype)) for v in (theta_b0, delta_m_b, omega_d))
    )
    plant_coeffs, nominal_coeffs = model_coeffs(
        PAIRINGS[controller], delta_m_b, dtype, nominal, plant
    )
    g = controller_gains(controller, gains, dtype)
    control = _CONTROL[controller]
    step_fn = integrator or rk4_step
    n = plant_coeffs.n_dof
    x: State = [theta_b0.copy()] + [np.zeros(theta_b0.shape, dtype) for _ in range(2 * n - 1)]
    acc = metrics_init(x, n)
    dt = np.asarray(config.dt, dtype=dtype)
    torques, det = None, None
    with np.errstate(all="ignore"):  # diverging scenarios are masked, as in the library
        for k in range(config.n_steps):
            t = np.asarray(k, dtype=dtype) * dt
            if k % config.control_every == 0:  # the torques are held in between
                torques, det = control(nominal_coeffs, x, t, omega_d, g)
            x_next = step_fn(
                plant_coeffs, x, torques, dt, motor_reaction=motor_reaction, t=t, alive=acc["alive"]
            )
            acc, keep = metrics_update(acc, t, x, torques, det, x_next, omega_d, config)
            x = [np.where(keep, new, old) for new, old in zip(x_next, x, strict=True)]
        return metrics_finalize(acc, x, omega_d, config)


def model_coeffs(
    model: str,
    delta_m_b: np.ndarray,
    dtype: np.dtype,
    nominal: dict[str, float] | None = None,
    plant: dict[str, Any] | None = None,
) -> tuple[Any, Any]:
    """The plant's and the controller's coefficients of `model`: Table 2 with the `nominal`
    overrides for both, the `plant` ones for the plant only, whose m_b also gets Δm_b."""
    nominal_values = {k: float(getattr(TABLE_2, k)) for k in PARAM_NAMES}
    nominal_values.update(nominal or {})
    plant_values: dict[str, Any] = {**nominal_values, **(plant or {})}
    plant_values["m_b"] = np.asarray(plant_values["m_b"], dtype=dtype) + delta_m_b
    coeffs = _COEFFS[model]
    return coeffs(Params(plant_values, dtype)), coeffs(Params(nominal_values, dtype))


def solve_ivp_integrator(rtol: float = 1e-10, atol: float = 1e-10, method: str = "RK45"):
    """An `integrator` for `simulate_numpy`: one `scipy.integrate.solve_ivp` call per
    scenario per zero-order-hold interval, the torques held, fallen scenarios skipped.

    What a per-scenario scipy user would write: the right-hand side works on Python floats
    (`math.sin`, the same closed forms), the controller stays the vectorized NumPy one.
    float64 only.
    """
    from scipy.integrate import solve_ivp

    cache: dict[int, list[Any]] = {}

    def step(coeffs: Any, x: State, torques, dt, motor_reaction: bool = False, t=0.0, alive=None):
        n = coeffs.n_dof
        n_scen = x[0].shape[0]
        if id(coeffs) not in cache:  # per-scenario float coefficients, built once per run
            cache.clear()
            cache[id(coeffs)] = [_scalar_coeffs(coeffs, i) for i in range(n_scen)]
        per = cache[id(coeffs)]
        out = [xi.copy() for xi in x]
        t0, t1 = float(t), float(t) + float(dt)
        for i in range(n_scen):
            if alive is not None and not alive[i]:
                continue
            tau_i = [float(tq[i]) for tq in torques]

            def rhs(_t, y, c_i=per[i], tau_i=tau_i):
                y = y.tolist()
                return y[n:] + accelerations(c_i, y[:n], y[n:], tau_i, motor_reaction, math)

            y0 = np.array([float(xi[i]) for xi in x])
            sol = solve_ivp(rhs, (t0, t1), y0, method=method, rtol=rtol, atol=atol)
            y1 = sol.y[:, -1] if sol.success else np.full(2 * n, np.nan)
            for j in range(2 * n):
                out[j][i] = y1[j]
        return out

    return step


def _scalar_coeffs(coeffs: Any, index: int) -> Any:
    """The coefficients of scenario `index` as Python floats."""
    out = object.__new__(type(coeffs))
    for name, value in vars(coeffs).items():
        value = np.asarray(value)
        setattr(out, name, float(value[index] if value.ndim else value))
    return out
