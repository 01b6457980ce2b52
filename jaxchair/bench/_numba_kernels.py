"""The numba peer's compiled code: one scalar closed-loop rollout per scenario, scenarios in
parallel (`prange`), float64.

Imported only by `jaxchair.bench._numba` once numba is known to be importable, since this
module needs numba at import (its functions are compiled on first call and cached on disk).

The state of both models is the 6-tuple (θ_b, θ_w, θ_p, θ̇_b, θ̇_w, θ̇_p); the conventional
chair's pendulum entries stay exactly 0 (every stage adds 0 · dt), so one RK4, one metrics
update and one output layout serve both. A model's coefficients are the 10 products of
parameters in `COEFFS` (the conventional chair uses M11, M12_B, M22 and G1_B), built once
per scenario by `jaxchair.bench._numba`; the equations are those of the NumPy baseline
(`jaxchair.bench._numpy`), written for scalars.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from jaxchair.bench._numpy import inverse_sym2, inverse_sym3, solve_sym2, solve_sym3

# The coefficient vector: `jaxchair.bench._numpy.PendulumCoeffs`'s products, in this order.
COEFFS = ("m11", "m11_p", "m12_b", "m12_bp", "m13", "m13_p", "m22", "h2_b", "g1_b", "g_bp")
M11, M11_P, M12_B, M12_BP, M13, M13_P, M22, H2_B, G1_B, G_BP = range(len(COEFFS))
# The gains vector: QSMC (c1, c2, rho1, rho2, eps1, eps2); HSMC (c1, c2, alpha, beta, k1, k2).
C1, C2, G3, G4, G5, G6 = range(6)
# The config vector (`SimConfig`'s floats).
CONFIG = ("dt", "theta_fall", "theta_p_max", "balance_theta_b", "balance_dtheta_b")
DT, THETA_FALL, THETA_P_MAX, BAL_B, BAL_DB = range(len(CONFIG))
# The output has one row per accumulated metric, in `jaxchair.sim._metrics.ACCUMULATED_NAMES`
# order (booleans 0 / 1; the judged ones are added by `with_verdicts`);
# a row out of place fails the bench's agreement check, which then refuses the kernel.
N_OUTPUTS = 21

# No fast-math: NaN and inf must be seen. NumPy's error model: x / 0 is inf or NaN (a diverging
# run, frozen by the metrics) instead of Python's ZeroDivisionError, with no check per division.
_jit = numba.njit(cache=True, fastmath=False, error_model="numpy")
# The NumPy baseline's closed-form solves and inverses are plain arithmetic: compiled here
# for scalars, the same operations in the same order.
_solve_sym3, _inverse_sym3 = _jit(solve_sym3), _jit(inverse_sym3)
_solve_sym2, _inverse_sym2 = _jit(solve_sym2), _jit(inverse_sym2)


# -- models ---------------------------------------------------------------------------------


@_jit
def _pendulum_terms(c, x):
    """Appendix A's M upper triangle, H and G (G2 = 0) at state `x`, as a flat tuple."""
    sin_b, cos_b = math.sin(x[0]), math.cos(x[0])
    sin_p, cos_p = math.sin(x[2]), math.cos(x[2])
    sin_bp = sin_b * cos_p + cos_b * sin_p
    cos_bp = cos_b * cos_p - sin_b * sin_p
    db, dp = x[3], x[5]
    m12 = c[M12_B] * cos_b - c[M12_BP] * cos_bp
    m23 = -c[M12_BP] * cos_bp
    h2 = -c[H2_B] * (db * db) * sin_b + c[M12_BP] * ((db + dp) * (db + dp)) * sin_bp
    g3 = c[G_BP] * sin_bp
    g1 = -c[G1_B] * sin_b + g3
    if c[M13_P] != 0.0:  # the joint offset b's terms; b = 0 in Table 2, as the library skips
        m11 = c[M11] - c[M11_P] * cos_p
        m13 = c[M13] - c[M13_P] * cos_p
        h1 = c[M13_P] * (dp * dp + 2.0 * db * dp) * sin_p
        h3 = -c[M13_P] * (db * db) * sin_p
    else:
        m11, m13, h1, h3 = c[M11], c[M13], 0.0, 0.0
    return m11, m12, m13, c[M22], m23, c[M13], h1, h2, h3, g1, g3


@_jit
def _pendulum_field(c, x, tau_w, tau_p):
    """ẋ of the pendulum chair: q̈ = M⁻¹ (Q − H − G), Q = [0, τ_w, τ_p]."""
    m11, m12, m13, m22, m23, m33, h1, h2, h3, g1, g3 = _pendulum_terms(c, x)
    a = _solve_sym3(m11, m12, m13, m22, m23, m33, -h1 - g1, tau_w - h2, tau_p - h3 - g3)
    return x[3], x[4], x[5], a[0], a[1], a[2]


@_jit
def _conventional_terms(c, x):
    """Section 3.1's M (m11, m12, m22), H2 and G1 (H1 = G2 = 0) at state `x`."""
    sin_b, cos_b = math.sin(x[0]), math.cos(x[0])
    db = x[3]
    return c[M11], c[M12_B] * cos_b, c[M22], -c[M12_B] * (db * db) * sin_b, -c[G1_B] * sin_b


@_jit
def _conventional_field(c, x, tau_w):
    """ẋ of the conventional chair (θ_p, θ̇_p stay 0): Q = [0, τ_w], Cramer's rule."""
    m11, m12, m22, h2, g1 = _conventional_terms(c, x)
    a = _solve_sym2(m11, m12, m22, -g1, tau_w - h2)
    return x[3], x[4], 0.0, a[0], a[1], 0.0


@_jit
def _field(pendulum, c, x, tau_w, tau_p):
    if pendulum:
        return _pendulum_field(c, x, tau_w, tau_p)
    return _conventional_field(c, x, tau_w)


@_jit
def _axpy(x, a, k):
    return (
        x[0] + a * k[0],
        x[1] + a * k[1],
        x[2] + a * k[2],
        x[3] + a * k[3],
        x[4] + a * k[4],
        x[5] + a * k[5],
    )


@_jit
def _rk4(pendulum, c, x, tau_w, tau_p, dt):
    """One classical RK4 step with the torques held (zero-order hold)."""
    half = dt / 2.0
    k1 = _field(pendulum, c, x, tau_w, tau_p)
    k2 = _field(pendulum, c, _axpy(x, half, k1), tau_w, tau_p)
    k3 = _field(pendulum, c, _axpy(x, half, k2), tau_w, tau_p)
    k4 = _field(pendulum, c, _axpy(x, dt, k3), tau_w, tau_p)
    s = dt / 6.0
    return (
        x[0] + s * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
        x[1] + s * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
        x[2] + s * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
        x[3] + s * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3]),
        x[4] + s * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4]),
        x[5] + s * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5]),
    )


# -- controllers (on the nominal model) --------------------------------------------------------


@_jit
def _qsmc(c, x, t, omega, k):
    """QSMC (Eqs. 5, 22, 23) with Eq. 23 as the 2×2 solve: (τ_w, τ_p, det)."""
    m11, m12, m13, m22, m23, m33, h1, h2, h3, g1, g3 = _pendulum_terms(c, x)
    i11, i12, i13, i22, i23, _i33 = _inverse_sym3(m11, m12, m13, m22, m23, m33)
    hg1, hg2, hg3 = h1 + g1, h2, h3 + g3
    e1, e2, e3, e4 = x[0], x[3], x[1] - omega * t, x[4] - omega
    s1 = k[C1] * e1 + e2
    s2 = k[C2] * e3 + e4
    f1 = -k[G3] * s1 / (abs(s1) + k[G5]) - k[C1] * e2 + (i11 * hg1 + i12 * hg2 + i13 * hg3)
    f2 = -k[G4] * s2 / (abs(s2) + k[G6]) - k[C2] * e4 + (i12 * hg1 + i22 * hg2 + i23 * hg3)
    det = i12 * i23 - i13 * i22
    if det == 0.0:  # a singular decoupling matrix: no torque, as the library
        return 0.0, 0.0, det
    return (i23 * f1 - i13 * f2) / det, (i12 * f2 - i22 * f1) / det, det


@_jit
def _sign(s):
    if s > 0.0:
        return 1.0
    if s < 0.0:
        return -1.0
    return s  # sign(0) = 0 (and NaN stays NaN)


@_jit
def _hsmc(c, x, t, omega, k):
    """HSMC (Eqs. 5, 10, 11, 12, 17): (τ_w, 0, NaN), HSMC having no decoupling matrix."""
    m11, m12, m22, h2, g1 = _conventional_terms(c, x)
    i11, i12, i22 = _inverse_sym2(m11, m12, m22)
    e1, e2, e3, e4 = x[0], x[3], x[1] - omega * t, x[4] - omega
    s1 = k[C1] * e1 + e2
    s2 = k[C2] * e3 + e4
    alpha, beta = k[G3], k[G4]
    tau_w1 = (-k[C1] * e2 + i11 * g1 + i12 * h2) / i12
    tau_w2 = (-k[C2] * e4 + i12 * g1 + i22 * h2) / i22
    s_s = alpha * s1 + beta * s2
    tau_ws = (-k[G5] * _sign(s_s) - k[G6] * s_s - alpha * i12 * tau_w2 - beta * i22 * tau_w1) / (
        alpha * i12 + beta * i22
    )
    return tau_w1 + tau_w2 + tau_ws, 0.0, np.nan


@_jit
def _control(pendulum, c, x, t, omega, k):
    if pendulum:
        return _qsmc(c, x, t, omega, k)
    return _hsmc(c, x, t, omega, k)


# -- the rollout ------------------------------------------------------------------------------


@_jit
def _finite(x):
    return (
        math.isfinite(x[0])
        and math.isfinite(x[1])
        and math.isfinite(x[2])
        and math.isfinite(x[3])
        and math.isfinite(x[4])
        and math.isfinite(x[5])
    )


@_jit
def _scenario(pendulum, plant, nominal, theta_b0, omega, k, cfg, n_steps, every, out, i):
    """One scenario's metrics-only run into column `i` of `out`: the library's loop and
    `jaxchair.sim._metrics` rules (alive masking, freezing at the fall or at the last
    finite state, the finite-sample rule)."""
    dt, theta_fall, bal_b = cfg[DT], cfg[THETA_FALL], cfg[BAL_B]
    x = (theta_b0, 0.0, 0.0, 0.0, 0.0, 0.0)
    alive, diverged = True, False
    t_fall = np.nan
    max_b, max_p = abs(theta_b0), 0.0
    last_unsettled = sum_sq = n_samples = energy_w = energy_p = 0.0
    peak_tw = peak_tp = peak_pw = peak_pp = 0.0
    min_det = np.inf
    tau_w = tau_p = det = 0.0
    for step in range(n_steps):
        t = step * dt
        if step % every == 0:  # the torques are held in between (zero-order hold)
            tau_w, tau_p, det = _control(pendulum, nominal, x, t, omega, k)
        x_next = _rk4(pendulum, plant, x, tau_w, tau_p, dt)
        finite = _finite(x_next)
        abs_b = abs(x_next[0])
        fell_now = alive and (not finite or abs_b >= theta_fall)
        power_w, power_p = tau_w * x[4], tau_p * x[5]
        if (
            alive
            and math.isfinite(tau_w)
            and math.isfinite(tau_p)
            and math.isfinite(power_w)
            and math.isfinite(power_p)
        ):  # a sample counts while alive and finite
            sum_sq += (x[4] - omega) * (x[4] - omega)
            n_samples += 1.0
            energy_w += abs(power_w) * dt
            energy_p += abs(power_p) * dt
            peak_tw = max(peak_tw, abs(tau_w))
            peak_tp = max(peak_tp, abs(tau_p))
            peak_pw = max(peak_pw, abs(power_w))
            peak_pp = max(peak_pp, abs(power_p))
        if alive and math.isfinite(det):
            min_det = min(min_det, abs(det))
        t_next = t + dt
        if alive and not finite:
            diverged = True
        if fell_now:
            t_fall = t_next
        if alive and finite:  # the state after the step is visited, and kept
            max_b = max(max_b, abs_b)
            max_p = max(max_p, abs(x_next[2]))
            if abs_b > bal_b:
                last_unsettled = t_next
            x = x_next  # otherwise frozen where it fell, or at its last finite state
        alive = alive and not fell_now
    overrun = max_p > cfg[THETA_P_MAX]
    balanced = alive and abs(x[0]) < bal_b and abs(x[3]) < cfg[BAL_DB] and not overrun
    values = (
        0.0 if alive else 1.0,
        1.0 if diverged else 0.0,
        1.0 if balanced else 0.0,
        1.0 if overrun else 0.0,
        t_fall,
        max_b,
        max_p,
        x[0],
        x[3],
        x[4],
        x[4] - omega,
        math.sqrt(sum_sq / max(n_samples, 1.0)),
        last_unsettled,
        peak_tw,
        peak_tp,
        peak_pw,
        peak_pp,
        energy_w,
        energy_p,
        np.nan if math.isinf(min_det) else min_det,
        0.0,  # saturated_fraction: no torque limits here
    )
    for j in range(len(values)):
        out[j, i] = values[j]


@numba.njit(cache=True, parallel=True, error_model="numpy")
def rollout(pendulum, plant, nominal, theta_b0, omega_d, gains, cfg, n_steps, every, out):
    """Metrics-only closed-loop runs of every scenario, on all numba threads.

    Arguments:
    - `pendulum`: True for the pendulum chair under QSMC, False for the conventional one
      under HSMC.
    - `plant`: (n, 10) float64, each scenario's plant coefficients (`COEFFS`).
    - `nominal`: (10,) the controller's coefficients.
    - `theta_b0`, `omega_d`: (n,) initial pitch, desired wheel speed.
    - `gains`: (6,) the controller's gains (see `C1`..`G6`).
    - `cfg`: (5,) `CONFIG`'s values; `n_steps`, `every`: steps and control period.
    - `out`: (N_OUTPUTS, n) float64, written.
    """
    for i in numba.prange(theta_b0.shape[0]):
        _scenario(
            pendulum, plant[i], nominal, theta_b0[i], omega_d[i], gains, cfg, n_steps, every, out, i
        )
