"""The numba peer: a hand-written parallel kernel of the same rollout, what a
performance-minded user would write instead of jaxchair.

Scalar code, one scenario per `prange` iteration on all of numba's threads, float64, the
same equations as the NumPy baseline (`jaxchair.bench._numpy`: Appendix A and Section 3.1,
QSMC and HSMC on the nominal model, classical RK4 with the torques held over each step) and
the same metrics and freezing (`jaxchair.sim._metrics`), every step computed, a fallen
scenario's frozen ones too, as the engine does. The kernel itself is
`jaxchair.bench._numba_kernels`; this module needs no numba to import, so `jaxchair bench`
reports the peer as skipped where numba is missing.
"""

from __future__ import annotations

from collections.abc import Callable
from types import ModuleType
from typing import Any

import numpy as np

from jaxchair.bench._numpy import PAIRINGS, controller_gains, model_coeffs
from jaxchair.bench._numpy_metrics import with_verdicts
from jaxchair.sim import ACCUMULATED_NAMES, SimConfig

_BOOLEANS = ("fell", "diverged", "balanced", "pendulum_overrun")
# Each controller's gains in the kernel's order (`_numba_kernels.C1` .. `G6`).
_GAIN_ORDER = {
    "qsmc": ("c1", "c2", "rho1", "rho2", "eps1", "eps2"),
    "hsmc": ("c1", "c2", "alpha", "beta", "k1", "k2"),
}


def load_kernels() -> ModuleType:
    """The compiled kernels' module (imports numba; ImportError where it is missing)."""
    from jaxchair.bench import _numba_kernels

    return _numba_kernels


def numba_runner(
    theta_b0: Any,
    delta_m_b: Any,
    omega_d: Any,
    *,
    controller: str = "qsmc",
    config: SimConfig = SimConfig(),
) -> tuple[Callable[[int], dict[str, np.ndarray]], int]:
    """The kernel's inputs for a batch of scenarios, built once; returns `(run, threads)`:
    `run(n_steps)` gives SPEC's metrics (name -> array, as `jaxchair.Metrics`) after
    `n_steps` steps of `config.dt` (the horizon is a run-time argument, so one compiled
    kernel serves every horizon and a timed call holds no set-up), `threads` numba's.

    Arguments:
    - `theta_b0`, `delta_m_b`, `omega_d`: scenario inputs, scalars or 1-D arrays (broadcast).
    - `controller`: `"qsmc"` (pendulum model, default) or `"hsmc"` (conventional model),
      with the paper's gains; Table 2 for the controller, Δm_b added to the plant's m_b.
    - `config`: step, control period and thresholds (as the library's `SimConfig`).
    """
    kernels = load_kernels()
    f64 = np.float64
    inputs = (np.atleast_1d(np.asarray(v, f64)) for v in (theta_b0, delta_m_b, omega_d))
    theta_b0, delta_m_b, omega_d = (np.ascontiguousarray(v) for v in np.broadcast_arrays(*inputs))
    n = theta_b0.shape[0]
    model = PAIRINGS[controller]
    plant, nominal = model_coeffs(model, delta_m_b, np.dtype(f64))
    plant_c = np.ascontiguousarray(
        np.stack([np.broadcast_to(v, (n,)) for v in _coefficients(kernels, plant)], axis=1)
    )
    nominal_c = np.array([float(v) for v in _coefficients(kernels, nominal)])
    g = controller_gains(controller, None, f64)
    gain_vec = np.array([float(g[name]) for name in _GAIN_ORDER[controller]])
    cfg = np.array([float(getattr(config, name)) for name in kernels.CONFIG])
    assert kernels.N_OUTPUTS == len(ACCUMULATED_NAMES)

    def run(n_steps: int) -> dict[str, np.ndarray]:
        out = np.empty((kernels.N_OUTPUTS, n))
        kernels.rollout(
            model == "pendulum",
            plant_c,
            nominal_c,
            theta_b0,
            omega_d,
            gain_vec,
            cfg,
            int(n_steps),
            config.control_every,
            out,
        )
        accumulated = {
            name: out[j].astype(bool) if name in _BOOLEANS else out[j]
            for j, name in enumerate(ACCUMULATED_NAMES)
        }
        return with_verdicts(accumulated, omega_d, config)

    import numba  # loaded with the kernels

    return run, numba.get_num_threads()


def _coefficients(kernels: ModuleType, coeffs: Any) -> list[Any]:
    """A `_numpy` coefficients object as the kernel's `COEFFS` vector: the conventional
    chair's H2 coefficient is its M12's (m_b r l), and its pendulum products are zero."""
    values = vars(coeffs)
    if coeffs.n_dof == 2:
        values = {"h2_b": values["m12_b"], **values}
    return [values.get(name, 0.0) for name in kernels.COEFFS]
