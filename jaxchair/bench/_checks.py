"""The agreement check: before anything is timed, every implementation must give the metrics
of the library's own `simulate` (vmapped, float64) on a few scenarios, one of which falls.
One that disagrees is `WRONG` and gets no number."""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxchair.bench._machine import enable_x64
from jaxchair.bench._numpy import simulate_numpy, solve_ivp_integrator
from jaxchair.bench._peers import PEERS
from jaxchair.bench._scenarios import (
    CONTROLLER,
    DT,
    MODEL,
    OMEGA_D,
    check_points,
    steps_for_batch,
)
from jaxchair.bench._settings import (
    FLOAT32_RTOL,
    FLOAT64_RTOL,
    SCIPY_RTOL,
    SCIPY_TOL,
    BenchSettings,
)
from jaxchair.sim import METRIC_NAMES, SimConfig

SCIPY_CHECK_METRICS = (
    "fell",
    "max_abs_theta_b",
    "max_abs_theta_p",
    "peak_abs_tau_w",
    "peak_abs_tau_p",
    "peak_abs_power_w",
    "energy_w",
    "final_dtheta_w",
)
WRONG = "WRONG"
# The peers' config: the horizon is each call's `n_steps`, so one config (and one compile
# per batch shape) serves the check and every timed call.
PEER_CONFIG = SimConfig(dt=DT)


def run_checks(
    s: BenchSettings, runner: Any, say: Callable[[str], None]
) -> dict[str, dict[str, Any]]:
    """Check each implementation and dtype of the settings `s` (jaxchair through `runner`,
    an `_EngineRunner`) against the reference; one report per `impl/dtype`."""
    n_check, t_check = s.check
    steps = steps_for_batch(1, t_check)
    points = check_points(n_check, s.seed)
    say(f"checking on {n_check} scenarios x {t_check} s (one falls) against jaxchair.simulate")
    reference = reference_metrics(points, steps)
    checks: dict[str, dict[str, Any]] = {}
    for dtype in s.dtypes:
        rtol = FLOAT64_RTOL if dtype == "float64" else FLOAT32_RTOL
        if s.runs("jaxchair"):
            got = runner.metrics(dtype, points, steps)
            checks[f"jaxchair/{dtype}"] = compare_metrics(got, reference, rtol)
        if s.runs("numpy"):
            checks[f"numpy/{dtype}"] = _check_numpy(
                points, steps, dtype, reference, rtol, s.numpy_plant
            )
    if s.runs("scipy"):
        checks["scipy/float64"] = _check_scipy(points, s.scipy_check, s.numpy_plant)
    for name in s.available_peers:
        checks[f"{name}/float64"] = check_peer(name, points, steps, reference)
    reference_falls = int(np.sum(reference["fell"]))
    for key, report in checks.items():
        # The scipy check runs on fewer scenarios, without the falling one.
        report["reference_falls"] = reference_falls if key.split("/")[0] != "scipy" else None
        state = "ok" if report["ok"] else f"{WRONG}: " + "; ".join(report["failures"][:3])
        say(f"  {key}: {state} (worst scaled error {report['worst_scaled_error']})")
    return checks


def passed(checks: dict[str, dict[str, Any]], impl: str, dtype: str) -> bool:
    """Did `impl` in `dtype` pass its check? (Not checked: no.)"""
    return checks.get(f"{impl}/{dtype}", {"ok": False})["ok"]


def _check_numpy(
    points: dict[str, np.ndarray],
    steps: int,
    dtype: str,
    reference: dict[str, np.ndarray],
    rtol: float,
    plant: dict[str, float] | None,
) -> dict[str, Any]:
    """The NumPy baseline's report; it must also have computed in `dtype`."""
    got = simulate_numpy(
        points["theta_b0"].astype(np.dtype(dtype)),
        points["delta_m_b"].astype(np.dtype(dtype)),
        OMEGA_D,
        config=SimConfig(T=steps * DT, dt=DT),
        **({"plant": plant} if plant else {}),
    )
    report = compare_metrics(got, reference, rtol)
    if not all(v.dtype in (np.bool_, np.dtype(dtype)) for v in got.values()):
        report["ok"] = False
        report["failures"].append(f"numpy baseline did not compute in {dtype}")
    return report


def check_peer(
    name: str, points: dict[str, np.ndarray], steps: int, reference: dict[str, np.ndarray]
) -> dict[str, Any]:
    """A peer's report (float64, `FLOAT64_RTOL`): its metrics after `steps` steps of the
    check scenarios against the reference's."""
    run, _workers = PEERS[name].load_runner()(
        points["theta_b0"], points["delta_m_b"], OMEGA_D, controller=CONTROLLER, config=PEER_CONFIG
    )
    return compare_metrics(run(steps), reference, FLOAT64_RTOL)


def _check_scipy(
    points: dict[str, np.ndarray], scenarios_s: tuple[int, float], plant: dict[str, float] | None
) -> dict[str, Any]:
    """The scipy loop's report on the first `scenarios_s[0]` scenarios, on the metrics that
    RK45 and fixed-step RK4 share to `SCIPY_RTOL`, over its own (shorter) horizon."""
    n_sc, t_sc = scenarios_s
    steps = steps_for_batch(1, t_sc)
    sc_points = {k: v[:n_sc] for k, v in points.items()}
    got = simulate_numpy(
        sc_points["theta_b0"],
        sc_points["delta_m_b"],
        OMEGA_D,
        config=SimConfig(T=steps * DT, dt=DT),
        integrator=solve_ivp_integrator(SCIPY_TOL, SCIPY_TOL),
        **({"plant": plant} if plant else {}),
    )
    reference = reference_metrics(sc_points, steps)
    report = compare_metrics(got, reference, SCIPY_RTOL, SCIPY_CHECK_METRICS)
    report["scenarios_s"] = [n_sc, t_sc]
    return report


@functools.lru_cache(maxsize=8)
def _reference_fn(n_steps: int) -> Callable[..., Any]:
    from jaxchair.control import get_controller
    from jaxchair.physics import get_model
    from jaxchair.sim import make_scenario, simulate

    model, controller = get_model(MODEL), get_controller(CONTROLLER)
    config = SimConfig(T=n_steps * DT, dt=DT)

    def one(theta_b0, delta_m_b):
        scenario = make_scenario(
            model, theta_b0=theta_b0, omega_d=OMEGA_D, delta_m_b=delta_m_b, dtype=jnp.float64
        )
        return simulate(model, controller, scenario, config=config, record=False).metrics

    return jax.jit(jax.vmap(one))


def reference_metrics(points: dict[str, np.ndarray], n_steps: int) -> dict[str, np.ndarray]:
    """Metrics of the library's `simulate(..., record=False)`, vmapped, in float64."""
    enable_x64()
    m = _reference_fn(n_steps)(
        jnp.asarray(points["theta_b0"], jnp.float64), jnp.asarray(points["delta_m_b"], jnp.float64)
    )
    return {name: np.asarray(getattr(m, name)) for name in METRIC_NAMES}


def compare_metrics(
    candidate: dict[str, Any],
    reference: dict[str, Any],
    rtol: float,
    names: Sequence[str] | None = None,
) -> dict[str, Any]:
    """Does `candidate` give `reference`'s metrics? A JSON-ready report.

    Booleans must be equal; floats must have the same NaN pattern and agree to `rtol`
    relative to the metric's scale, the largest |reference| value over the scenarios (so a
    metric near zero in one scenario is held to the others' precision, not to 0). `names`
    defaults to every metric both have. Returns `ok`, `rtol`, `n_scenarios`, the worst
    scaled error per float metric (`errors`), the mismatching boolean counts, the worst
    metric and a list of human-readable `failures`.
    """
    names = [n for n in (names or METRIC_NAMES) if n in candidate and n in reference]
    failures: list[str] = []
    errors: dict[str, float | None] = {}
    mismatches: dict[str, int] = {}
    n_scen = 0
    for name in names:
        c, r = np.asarray(candidate[name]), np.asarray(reference[name])
        n_scen = max(n_scen, r.size)
        if c.shape != r.shape:
            failures.append(f"{name}: shape {c.shape} != {r.shape}")
        elif r.dtype == np.bool_ or c.dtype == np.bool_:
            bad = int(np.sum(c.astype(bool) != r.astype(bool)))
            mismatches[name] = bad
            if bad:
                failures.append(f"{name}: {bad} of {r.size} scenarios differ")
        else:
            errors[name] = _scaled_error(name, c, r, rtol, failures)
    finite = {k: v for k, v in errors.items() if v is not None}
    worst = max(finite, key=finite.get) if finite else None
    return {
        "ok": not failures,
        "rtol": rtol,
        "n_scenarios": int(n_scen),
        "metrics": list(names),
        "worst_metric": worst,
        "worst_scaled_error": finite.get(worst) if worst else None,
        "errors": errors,
        "bool_mismatches": mismatches,
        "failures": failures,
    }


def _scaled_error(
    name: str, c: np.ndarray, r: np.ndarray, rtol: float, failures: list[str]
) -> float | None:
    """A float metric's worst error over its scale (None: NaN patterns differ or not
    finite); what exceeds `rtol` is added to `failures`."""
    c64, r64 = c.astype(np.float64), r.astype(np.float64)
    nan_c, nan_r = np.isnan(c64), np.isnan(r64)
    if np.any(nan_c != nan_r):
        failures.append(f"{name}: NaN pattern differs in {int(np.sum(nan_c != nan_r))}")
        return None
    both = ~nan_r
    if not np.any(both):
        return 0.0
    scale = float(np.max(np.abs(r64[both])))
    scale = scale if scale > 0 and math.isfinite(scale) else 1.0
    err = float(np.max(np.abs(c64[both] - r64[both]))) / scale
    if not err <= rtol:
        failures.append(f"{name}: scaled error {err:.3g} > rtol {rtol:g}")
    return err if math.isfinite(err) else None
