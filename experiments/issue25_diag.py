"""Why the chairs miss issue 25's real-world box: ablation sweeps, failure modes, physical bounds.

Subcommands (run from the repository root with PYTHONPATH=$PWD):
- `ablate OUT NAME CONTROLLER GAINS MODE EFFECTS [SAMPLES]`: one `jaxchair sweep` of the box;
  MODE `full` (every effect on), `off` (EFFECTS, comma-separated, removed) or `only` (only
  EFFECTS on over the core: θ_b0 ±0.15, Δm_b ±10, flat, ω_d 1, no push/limits/lag/noise/delay).
- `analyze OUT RUN... [--bins]`: verdicts and failure modes per run, failures binned over inputs.
- `bounds`: linear bounds (no controller can do better) on θ_b0 and on the push, per chair.
- `nonlinear`: the same bounds achieved by a stiff clipped LQR that knows the plant.
- `corner`: share of the box beyond the push bounds.
- `beyond OUT RUN...`: per run, the samples whose push exceeds the linear push bound (wheel-only
  for the pendulum chair) and how many of them tracked.

The numbers and their reading are in the diag report of issue 25, not here.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np

EFFECTS = {  # effect -> (flags when on, flags when removed)
    "theta_b0": (
        ["--random", "theta_b0=uniform:-0.3:0.3"],
        ["--random", "theta_b0=uniform:-0.15:0.15"],
    ),
    "delta_m_b": (
        ["--random", "delta_m_b=uniform:-30:40"],
        ["--random", "delta_m_b=uniform:-10:10"],
    ),
    "slope": (["--random", "slope=uniform:-0.083:0.083"], []),
    "omega_d": (["--random", "omega_d=uniform:0:8"], ["--omega-d", "1"]),
    "push": (
        ["--random", "push_force=uniform:-300:300", "--push-start", "5", "--push-duration", "0.2"],
        [],
    ),
    "limits": (["--tau-w-max", "150", "--tau-p-max", "50"], []),
    "lag": (["--motor-lag", "0.01"], []),
    "noise": (["--noise", "theta_b=0.002", "--noise", "dtheta_b=0.02"], []),
    "delay": (["--delay-periods", "5"], []),
}
MODES = [
    "track",
    "slow",
    "unbal",
    "overrun",
    "fall<5",
    "fall@push",
    "fall>6",
    "diverged",
    "invalid",
]
INPUTS = ["theta_b0", "delta_m_b", "slope", "omega_d", "push_force"]
LIMITS = {"conventional": np.array([150.0]), "pendulum": np.array([150.0, 50.0])}
PUSH_T, REACT_D = 0.2, 0.005 + 0.010  # push duration; delay 5 ms + motor lag 10 ms


def ablate(out, name, controller, gains, mode, effects, samples="1024"):
    """Run one variant of the box with `jaxchair sweep`; append its wall time to times.txt."""
    chosen = effects.split(",")
    args = []
    for effect, (on_flags, off_flags) in EFFECTS.items():
        on = {"full": True, "off": effect not in chosen, "only": effect in chosen}[mode]
        args += on_flags if on else off_flags
    cmd = [sys.executable, "-m", "jaxchair", "sweep", "--controllers", controller]
    cmd += ["--gains", gains, *args, "--samples", samples, "--T", "20", "--quiet", "--overwrite"]
    cmd += ["--out", str(Path(out) / name)]
    start = time.time()
    with open(Path(out) / f"{name}.log", "w") as log:
        log.write(" ".join(cmd) + "\n")
        log.flush()
        rc = subprocess.call(cmd, stdout=log, stderr=subprocess.STDOUT)
    line = f"{name} rc={rc} wall={time.time() - start:.1f}s"
    print(line)
    with open(Path(out) / "times.txt", "a") as times:
        times.write(line + "\n")


def classify(ds):
    """Each sample's outcome: tracking, or the first failure mode that applies (MODES)."""
    var = lambda name: ds[name].isel(controller=0).values  # noqa: E731
    fell, balanced, tracking = var("fell"), var("balanced"), var("tracking")
    overrun, t_fall = var("pendulum_overrun"), var("t_fall")
    mode = np.full(fell.shape, "?", dtype=object)
    mode[tracking] = "track"
    mode[balanced & ~tracking] = "slow"  # upright, but the speed is off at T
    rest = ~balanced
    mode[rest & ~fell & ~overrun] = "unbal"  # upright, |θ_b| or |θ̇_b| outside the band at T
    mode[rest & ~fell & overrun] = "overrun"
    mode[rest & fell & (t_fall < 5)] = "fall<5"
    mode[rest & fell & (t_fall >= 5) & (t_fall < 6)] = "fall@push"
    mode[rest & fell & (t_fall >= 6)] = "fall>6"
    mode[var("diverged")] = "diverged"
    mode[var("invalid_input")] = "invalid"
    return mode


def analyze(out, runs, bins=False):
    """Print the verdict/failure-mode table of `runs`, and with `bins` the failures by input."""
    import xarray as xr

    print("| run | balanced % | tracking % | " + " | ".join(f"{m} %" for m in MODES[1:8]))
    print("|---|" + "---:|" * 9)
    datasets = {run: xr.open_dataset(Path(out) / run / "sweep.nc") for run in runs}
    for run, ds in datasets.items():
        mode = classify(ds)
        cells = [100 * ds[v].isel(controller=0).values.mean() for v in ("balanced", "tracking")]
        cells += [100 * np.mean(mode == m) for m in MODES[1:8]]
        print(f"| {run} | " + " | ".join(f"{c:.1f}" for c in cells) + " |")
    if not bins:
        return
    for run, ds in datasets.items():
        fail = classify(ds) != "track"
        print(f"\n{run}: not-tracking % by input bin")
        for name in INPUTS:
            if name not in ds.coords:
                continue
            x = ds[name].values
            edges = np.linspace(x.min(), x.max(), 6)
            index = np.clip(np.digitize(x, edges) - 1, 0, 4)
            cells = [f"{100 * fail[index == b].mean():.0f}" for b in range(5)]
            print(f"  {name} [{edges[0]:+.3g} .. {edges[-1]:+.3g}]: " + " ".join(cells))


def linear_bound(chair, delta_m_b, slope, omega_d=8.0, use_tau_p=True):
    """Upper bounds no controller can beat, from the plant linearized upright at ω_d.

    The unstable coordinate z = w·x (w the left eigenvector of the unstable eigenvalue λ) obeys
    ż = λ z + (w·B) u + (w·E) F; with |u_i| ≤ U_i − |u0_i| (u0 the slope's trim torque) |z|
    grows for every admissible u once |z| ≥ Σ |w·B_i| U_i / λ. θ_w and the speed do not enter
    z (θ_w is cyclic), so the bounds hold for any ω_d and initial speed.
    """
    import jax.numpy as jnp

    from jaxchair.control.lqr import linearize_upright
    from jaxchair.physics import TABLE_2, get_model, push_force

    model = get_model(chair)
    params = TABLE_2.replace(m_b=TABLE_2.m_b + delta_m_b, slope=slope)
    lin = linearize_upright(model, params, omega_d)
    a, b, u0 = (np.asarray(v) for v in (lin.a, lin.b, lin.u0))
    n = model.n_dof
    q0 = jnp.zeros(n)
    dq0 = q0.at[1].set(omega_d)
    # The acceleration is affine in the external force: its change per newton of push.
    per_newton = model.acceleration(
        q0, dq0, jnp.asarray(u0), params, external=push_force(model, q0, 1.0, params)
    ) - model.acceleration(q0, dq0, jnp.asarray(u0), params)
    e = np.concatenate([np.zeros(n), np.asarray(per_newton)])
    values, vectors = np.linalg.eig(a.T)
    k = int(np.argmax(values.real))
    lam, w = values[k].real, vectors[:, k].real
    limits = LIMITS[chair].copy()
    if chair == "pendulum" and not use_tau_p:
        limits[1] = 0.0
    budget = float(np.abs(w @ b) @ np.maximum(limits - np.abs(u0), 0.0))
    # Push from z = 0, counter-torque from REACT_D on: |w·E| F (e^{λτ} − 1) < budget e^{λ(τ−d)}.
    f_max = budget * np.exp(lam * (PUSH_T - REACT_D)) / (abs(w @ e) * np.expm1(lam * PUSH_T))
    return {"lam": lam, "u0": u0, "theta_max": budget / lam / abs(w[0]), "f_max": f_max}


def bounds():
    """Print the linear bounds over the box's corners."""
    print(
        "| chair | Δm_b | slope | λ 1/s | τ_w trim N·m | max θ_b0 rad | max push N | wheel only |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for chair in ("conventional", "pendulum"):
        for dmb in (-30.0, 0.0, 40.0):
            for slope in (0.0, 0.083):
                r = linear_bound(chair, dmb, slope)
                w = linear_bound(chair, dmb, slope, use_tau_p=False)
                only = f"{w['theta_max']:.3f} / {w['f_max']:.0f}" if chair == "pendulum" else "-"
                print(
                    f"| {chair} | {dmb:+.0f} | {slope:.3f} | {r['lam']:.2f} | {r['u0'][0]:.1f} "
                    f"| {r['theta_max']:.3f} | {r['f_max']:.0f} | {only} |"
                )


def stiff_lqr_run(chair, delta_m_b, slope, omega_d=8.0):
    """A jitted `run(theta_b0, force) -> survived` of the true plant under a stiff clipped LQR
    designed on that plant (RK4, dt 1 ms, no delay/lag/noise; push at 0.5 s for 0.2 s)."""
    import jax
    import jax.numpy as jnp
    import scipy.linalg

    from jaxchair.control.lqr import linearize_upright
    from jaxchair.physics import TABLE_2, get_model, push_force

    model = get_model(chair)
    params = TABLE_2.replace(m_b=TABLE_2.m_b + delta_m_b, slope=slope)
    lin = linearize_upright(model, params, omega_d)
    a, b, u0 = (np.asarray(v) for v in (lin.a, lin.b, lin.u0))
    n = model.n_dof
    weights = np.full(2 * n, 1e-2)
    weights[0], weights[n] = 1e4, 1e3
    if n == 3:
        weights[2], weights[5] = 1.0, 0.1  # keep the pendulum near its range
    r = np.eye(model.n_inputs) * 1e-4
    p = scipy.linalg.solve_continuous_are(a, b, np.diag(weights), r)
    gain = jnp.asarray(np.linalg.solve(r, b.T @ p))
    limits = jnp.asarray(LIMITS[chair])

    def field(x, u, force):
        q, dq = x[:n], x[n:]
        external = push_force(model, q, force, params)
        return jnp.concatenate([dq, model.acceleration(q, dq, u, params, external=external)])

    @jax.jit
    def run(theta_b0, force, dt=1e-3, steps=4000):
        x0 = jnp.zeros(2 * n).at[0].set(theta_b0).at[n + 1].set(omega_d)

        def step(carry, k):
            x, worst_b, worst_p = carry
            t = k * dt
            err = x.at[1].add(-omega_d * t).at[n + 1].add(-omega_d)
            u = jnp.clip(jnp.asarray(u0) - gain @ err, -limits, limits)
            f = jnp.where((t >= 0.5) & (t < 0.7), force, 0.0)
            k1 = field(x, u, f)
            k2 = field(x + dt / 2 * k1, u, f)
            k3 = field(x + dt / 2 * k2, u, f)
            k4 = field(x + dt * k3, u, f)
            x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            theta_p = jnp.abs(x[2]) if n == 3 else 0.0
            return (x, jnp.maximum(worst_b, jnp.abs(x[0])), jnp.maximum(worst_p, theta_p)), None

        (x, worst_b, worst_p), _ = jax.lax.scan(step, (x0, 0.0, 0.0), jnp.arange(steps))
        return (worst_b < 1.2) & (jnp.abs(x[0]) < 0.05) & (worst_p <= np.pi / 2)

    return run


def bisect(survives, low, high, iterations=12):
    """The largest value in [low, high] for which `survives` holds (monotone), by bisection."""
    if not survives(low):
        return float("nan")
    if survives(high):
        return high
    for _ in range(iterations):
        mid = 0.5 * (low + high)
        low, high = (mid, high) if survives(mid) else (low, mid)
    return low


def survival_limits(run, iterations=12):
    """(largest push +F, largest push −F, largest +θ_b0, largest −θ_b0) that `run` survives."""
    return [
        bisect(lambda f: bool(run(0.0, f)), 0.0, 2000.0, iterations),
        bisect(lambda f: bool(run(0.0, -f)), 0.0, 2000.0, iterations),
        bisect(lambda th: bool(run(th, 0.0)), 0.0, 1.5, iterations),
        bisect(lambda th: bool(run(-th, 0.0)), 0.0, 1.5, iterations),
    ]


def nonlinear():
    """Print the push and θ_b0 a stiff plant-aware LQR achieves over the box's corners."""
    print("| chair | Δm_b | slope | push F+ N | push F− N | θ_b0+ rad | θ_b0− rad |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for chair in ("conventional", "pendulum"):
        for dmb in (-30.0, 0.0, 40.0):
            for slope in (0.0, 0.083):
                run = stiff_lqr_run(chair, dmb, slope)
                cells = survival_limits(run)
                print(
                    f"| {chair} | {dmb:+.0f} | {slope:.3f} | {cells[0]:.0f} | {cells[1]:.0f} "
                    f"| {cells[2]:.3f} | {cells[3]:.3f} |",
                    flush=True,
                )


def corner():
    """Print the share of the box (Monte Carlo) whose push exceeds each push bound."""
    from scipy.interpolate import RegularGridInterpolator

    rng = np.random.default_rng(0)
    size = 200_000
    dmb = rng.uniform(-30, 40, size)
    slope = np.abs(rng.uniform(-0.083, 0.083, size))
    force = np.abs(rng.uniform(-300, 300, size))
    points = np.stack([dmb, slope], 1)
    slopes = np.array([0.0, 0.083])
    grid_d = np.linspace(-30, 40, 15)
    for chair, use_tau_p in (("conventional", True), ("pendulum", False), ("pendulum", True)):
        grid = [
            [linear_bound(chair, d, s, use_tau_p=use_tau_p)["f_max"] for s in slopes]
            for d in grid_d
        ]
        f_max = RegularGridInterpolator((grid_d, slopes), np.array(grid))(points)
        label = f"{chair}{'' if use_tau_p else ' (wheel only)'}"
        print(f"linear bound, {label}: {100 * np.mean(force > f_max):.2f} % of the box")
    grid_d = np.array([-30.0, -25.0, -20.0, -15.0, -10.0, 0.0, 40.0])
    for chair in ("conventional", "pendulum"):
        grid = np.zeros((len(grid_d), len(slopes)))
        for i, d in enumerate(grid_d):
            for j, s in enumerate(slopes):
                run = stiff_lqr_run(chair, d, s)
                grid[i, j] = min(survival_limits(run, iterations=10)[:2])
        f_max = RegularGridInterpolator((grid_d, slopes), grid)(points)
        print(
            f"achieved by the stiff LQR, {chair}: {100 * np.mean(force > f_max):.2f} % of the box"
        )


def beyond(out, runs):
    """Print, per run, how many samples lie beyond the linear push bound and how they fared."""
    import xarray as xr
    from scipy.interpolate import RegularGridInterpolator

    slopes, grid_d = np.array([0.0, 0.083]), np.linspace(-30, 40, 15)
    bound = {
        chair: RegularGridInterpolator(
            (grid_d, slopes),
            np.array(
                [
                    [linear_bound(chair, d, s, use_tau_p=False)["f_max"] for s in slopes]
                    for d in grid_d
                ]
            ),
        )
        for chair in ("conventional", "pendulum")
    }
    print("| run | beyond the push bound | of them tracking | not tracking | of them beyond |")
    print("|---|---:|---:|---:|---:|")
    for run in runs:
        ds = xr.open_dataset(Path(out) / run / "sweep.nc")
        pendulum = str(ds["controller_name"].values[0]) in ("qsmc", "lqr_pm")
        chair = "pendulum" if pendulum else "conventional"
        slope = np.abs(ds["slope"].values) if "slope" in ds.coords else np.zeros(ds.sizes["sample"])
        f_max = bound[chair](np.stack([ds["delta_m_b"].values, slope], 1))
        out_of_reach = np.abs(ds["push_force"].values) > f_max
        fail = classify(ds) != "track"
        print(
            f"| {run} | {out_of_reach.sum()} ({100 * out_of_reach.mean():.1f} %) "
            f"| {np.sum(out_of_reach & ~fail)} | {fail.sum()} | {np.sum(out_of_reach & fail)} |"
        )


if __name__ == "__main__":
    import jax

    jax.config.update("jax_enable_x64", True)
    command, rest = sys.argv[1], sys.argv[2:]
    if command == "ablate":
        ablate(*rest)
    elif command == "beyond":
        beyond(rest[0], rest[1:])
    elif command == "analyze":
        analyze(rest[0], [r for r in rest[1:] if r != "--bins"], bins="--bins" in rest)
    else:
        {"bounds": bounds, "nonlinear": nonlinear, "corner": corner}[command]()
