"""`jaxchair reproduce`: the paper's Section 5 re-run, figure by figure and claim by claim.

Writes per case the counterparts of Figures 2–21, `summary.json` (case -> controller ->
SPEC metrics), `report.md` (each of the paper's claims with the measured numbers and a
verdict) and the trajectories as NPZ. Verdicts follow the simulation, never the paper.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import numpy as np

from jaxchair.control import get_controller
from jaxchair.io import atomic_write_text, gains_to_dict, save_trajectory_npz, write_json
from jaxchair.plotting import plot_case_figures, plot_overview
from jaxchair.sim import PAPER_CASES, SimConfig
from jaxchair.studies.runner import RunResult, run_scenario
from jaxchair.studies.variants import VARIANTS, Variant

PAIRS = (("conventional", "hsmc"), ("pendulum", "qsmc"))
FIRST_FIGURE = {1: 2, 2: 12}

# Thresholds that turn the paper's words into checks; stated in the report next to each verdict.
SPEED_TOLERANCE = 0.05  # "reaches the desired wheel velocity": |θ̇_w(T) − ω_d| ≤ 5 % of ω_d
SURFACE_FRACTION = 0.05  # "sliding surfaces converge to zero": |σ(T)| ≤ 5 % of max |σ|
TORQUE_RATIO = (0.5, 2.0)  # "similar wheel torque": peak |τ_w| PM / CM within this range
POWER_RATIO = 0.5  # "much smaller wheel power": peak |P_w| PM / CM at most this
PENDULUM_FRACTION = 0.1  # "almost negligible": pendulum peak ≤ 10 % of the wheels' peak
PENDULUM_ANGLE = 0.35  # "very small" pendulum angle: max |θ_p| ≤ 0.35 rad (20°)


@dataclasses.dataclass
class Claim:
    """One of the paper's Section 5 claims: what it says, what we measured, the criterion
    that judges it, and whether it holds under our reading (SPEC)."""

    number: int
    claim: str
    measured: str
    criterion: str
    holds: bool


def _abs_max(run: RunResult, key: str, index: int | None = None) -> float:
    values = np.asarray(run.trajectory[key])
    if index is not None:
        values = values[:, index]
    alive = np.asarray(run.trajectory["alive"], dtype=bool)
    return float(np.max(np.abs(values[alive]))) if alive.any() else float("nan")


def _fall_note(*runs: RunResult) -> str:
    fallen = [r for r in runs if r.metrics["fell"]]
    return "; ".join(
        f"{r.controller.upper()} fell at t = {r.metrics['t_fall']:.3f} s" for r in fallen
    )


def _verdict(condition: bool, *runs: RunResult) -> bool:
    return bool(condition) and not any(r.metrics["fell"] for r in runs)


def evaluate_claims(
    case: int, cm: RunResult, pm: RunResult, omega_d: float, pm_rho2: float = 0.2
) -> list[Claim]:
    """The paper's Section 5 claims for one case, measured (see the module constants).

    `pm_rho2` is the QSMC reaching gain ρ2 in use, for the note on σ2's reaching time.
    """
    mc, mp = cm.metrics, pm.metrics
    claims: list[Claim] = []

    def add(claim: str, measured: str, criterion: str, holds: bool, *runs: RunResult) -> None:
        note = _fall_note(*runs)
        measured = f"{measured} ({note})" if note else measured
        claims.append(Claim(len(claims) + 1, claim, measured, criterion, _verdict(holds, *runs)))

    rate_cm, rate_pm = _abs_max(cm, "dq", 0), _abs_max(pm, "dq", 0)
    add(
        "Pitch angle and pitch rate range smaller with PM (Figs. 2-3)",
        f"max|θ_b| CM {mc['max_abs_theta_b']:.4f}, PM {mp['max_abs_theta_b']:.4f} rad; "
        f"max|θ̇_b| CM {rate_cm:.4f}, PM {rate_pm:.4f} rad/s",
        "PM < CM for both",
        mp["max_abs_theta_b"] < mc["max_abs_theta_b"] and rate_pm < rate_cm,
        cm,
        pm,
    )
    add(
        "Wheel speed reaches ω_d with both methods (Fig. 4)",
        f"θ̇_w(T) CM {mc['final_dtheta_w']:.3f}, PM {mp['final_dtheta_w']:.3f} rad/s, ω_d = {omega_d:g}",
        f"|θ̇_w(T) − ω_d| ≤ {SPEED_TOLERANCE:.0%} of ω_d",
        max(abs(mc["final_speed_error"]), abs(mp["final_speed_error"]))
        <= SPEED_TOLERANCE * abs(omega_d),
        cm,
        pm,
    )
    parts, converged = [], True
    for run in (cm, pm):
        for name in ("sigma1", "sigma2", "sigma_s"):
            if name not in run.trajectory:
                continue
            final = abs(float(run.trajectory[name][-1]))
            peak = _abs_max(run, name)
            converged &= final <= SURFACE_FRACTION * peak
            parts.append(f"{run.controller.upper()} {name} {final:.2e} (max {peak:.3g})")
    # Eq. 22 bounds |σ̇| by ρ: from |σ2(0)| = |ω_d| QSMC needs at least |ω_d| / ρ2 to reach σ2 = 0.
    reach_time = abs(omega_d) / float(pm_rho2) if pm_rho2 else float("inf")
    parts.append(
        f"(Eq. 22 caps |σ̇2| at ρ2 = {float(pm_rho2):g}/s, so QSMC needs ≥ {reach_time:.0f} s "
        f"to bring σ2 from {-abs(omega_d):g} to 0)"
    )
    add(
        "All sliding surfaces converge to zero (Figs. 5-6)",
        "|σ(T)|: " + ", ".join(parts),
        f"|σ(T)| ≤ {SURFACE_FRACTION:.0%} of max|σ|",
        converged,
        cm,
        pm,
    )
    ratio_tau = mp["peak_abs_tau_w"] / mc["peak_abs_tau_w"]
    add(
        "Wheel torque similar with both methods (Fig. 7)",
        f"peak|τ_w| CM {mc['peak_abs_tau_w']:.2f}, PM {mp['peak_abs_tau_w']:.2f} N·m (PM/CM {ratio_tau:.2f})",
        f"{TORQUE_RATIO[0]} ≤ PM/CM ≤ {TORQUE_RATIO[1]}",
        TORQUE_RATIO[0] <= ratio_tau <= TORQUE_RATIO[1],
        cm,
        pm,
    )
    ratio_p = mp["peak_abs_power_w"] / mc["peak_abs_power_w"]
    ratio_e = mp["energy_w"] / mc["energy_w"]
    add(
        "Wheel power much smaller with PM (Fig. 8)",
        f"peak|P_w| CM {mc['peak_abs_power_w']:.1f}, PM {mp['peak_abs_power_w']:.1f} W (PM/CM {ratio_p:.2f}); "
        f"∫|P_w|dt CM {mc['energy_w']:.0f}, PM {mp['energy_w']:.0f} J (PM/CM {ratio_e:.2f})",
        f"peak PM/CM ≤ {POWER_RATIO}",
        ratio_p <= POWER_RATIO,
        cm,
        pm,
    )
    add(
        "Pendulum torque and power almost negligible (Figs. 9-10)",
        f"peak|τ_p| {mp['peak_abs_tau_p']:.2f} N·m vs peak|τ_w| {mp['peak_abs_tau_w']:.2f}; "
        f"peak|P_p| {mp['peak_abs_power_p']:.2f} W vs peak|P_w| {mp['peak_abs_power_w']:.1f}",
        f"pendulum peaks ≤ {PENDULUM_FRACTION:.0%} of the wheels'",
        mp["peak_abs_tau_p"] <= PENDULUM_FRACTION * mp["peak_abs_tau_w"]
        and mp["peak_abs_power_p"] <= PENDULUM_FRACTION * mp["peak_abs_power_w"],
        pm,
    )
    theta_p = np.asarray(pm.trajectory["q"])[np.asarray(pm.trajectory["alive"], dtype=bool), 2]
    add(
        "Pendulum angle range very small (Fig. 11)",
        f"θ_p within [{theta_p.min():.3f}, {theta_p.max():.3f}] rad, max|θ_p| {mp['max_abs_theta_p']:.3f}",
        f"max|θ_p| ≤ {PENDULUM_ANGLE} rad",
        mp["max_abs_theta_p"] <= PENDULUM_ANGLE,
        pm,
    )
    return claims


def _cell(text: str) -> str:
    """Markdown table cell: a literal | would end the cell."""
    return text.replace("|", "\\|")


def _claims_table(claims: list[Claim]) -> list[str]:
    lines = [
        "| # | paper's claim | measured | criterion | verdict |",
        "| --- | --- | --- | --- | --- |",
    ]
    for c in claims:
        verdict = "holds" if c.holds else "**does not hold**"
        cells = [str(c.number), c.claim, c.measured, c.criterion]
        lines.append("| " + " | ".join(_cell(x) for x in cells) + f" | {verdict} |")
    return lines


def _metrics_table(runs: dict[str, RunResult]) -> list[str]:
    keys = [
        "balanced",
        "tracking",
        "fell",
        "t_fall",
        "max_abs_theta_b",
        "max_abs_theta_p",
        "peak_abs_tau_w",
        "peak_abs_tau_p",
        "peak_abs_power_w",
        "peak_abs_power_p",
        "energy_w",
        "energy_p",
        "final_dtheta_w",
        "settling_time",
    ]
    lines = [
        "| metric | " + " | ".join(f"{r.model} + {r.controller}" for r in runs.values()) + " |"
    ]
    lines.append("| --- |" + " --- |" * len(runs))
    for key in keys:
        cells = []
        for r in runs.values():
            v = r.metrics[key]
            cells.append(str(v) if isinstance(v, bool) else f"{v:.4g}")
        lines.append(f"| `{key}` | " + " | ".join(cells) + " |")
    return lines


def get_variant(name: str) -> Variant:
    """The variant `name` (see `VARIANTS`); unknown names raise, listing the choices."""
    if name not in VARIANTS:
        raise ValueError(f"unknown variant {name!r}; choose one of {', '.join(VARIANTS)}")
    return VARIANTS[name]


def _variant_settings(variant: Variant) -> str:
    """A variant's settings in one line of Markdown."""
    parts = []
    for key, value in variant.to_dict().items():
        if key in ("name", "description"):
            continue
        if isinstance(value, dict):
            value = ", ".join(f"{k} = {v:g}" for k, v in value.items())
        parts.append(f"`{key}` {value}")
    return "; ".join(parts)


def variant_options(variant: Variant | None, T: float, dt: float) -> tuple[SimConfig, dict]:
    """The `SimConfig` and the further `run_scenario` keywords of a variant (None: the paper)."""
    if variant is None:
        return SimConfig(T=T, dt=dt), {}
    config = dataclasses.replace(variant.config, T=T, dt=dt)
    # By name, so the variant's stages are decided as a sweep decides them (`stages_of`).
    options: dict[str, Any] = {"realism": variant.realism}
    return config, options


def reproduce(
    out_dir: str | Path,
    cases: tuple[int, ...] = (1, 2),
    T: float = 20.0,
    dt: float = 1e-3,
    gains: dict[str, Any] | None = None,
    log: Callable[[str], None] = print,
    variant: str | None = None,
) -> dict[str, Any]:
    """Re-run the paper's cases and write figures, `summary.json` and `report.md`.

    Arguments:
    - `out_dir`: output folder (created).
    - `cases`: which of the paper's cases (1, 2).
    - `T`, `dt`: horizon and RK4 step (SPEC: 20 s, 1 ms).
    - `gains`: controller name -> gains pytree; default the paper's gains.
    - `log`: where progress lines go.
    - `variant`: a name of `VARIANTS` (e.g. `"saturated"`, `"realistic"`) to re-run the
      cases on a less ideal chair, also written to `variant.json`; default the paper's.

    Returns the summary (case -> controller -> metrics).
    """
    chosen = get_variant(variant) if variant is not None else None
    config, options = variant_options(chosen, T, dt)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    gains = dict(gains or {})
    start = time.perf_counter()
    summary: dict[str, Any] = {}
    runs_by_case: dict[int, dict[str, RunResult]] = {}
    report = [
        "# jaxchair reproduction of the paper's Section 5",
        "",
        f"Settings: float64, classical RK4, dt = {dt:g} s, T = {T:g} s, controller "
        + ("at every step" if config.control_every == 1 else f"every {config.control_every} steps")
        + " with zero-order hold (SPEC). Plant uses m_b = m̂_b + Δm_b; controllers use the nominal Table 2 model.",
        "",
        "Gains: "
        + "; ".join(
            f"{c.upper()} {gains_to_dict(gains[c]) if c in gains else 'paper'}" for _, c in PAIRS
        ),
        "",
        "Verdicts are what the simulation shows; each criterion turns the paper's words into a number.",
        "A claim about a chair that fell does not hold.",
        "",
    ]
    if chosen is not None:
        report[1:1] = [
            "",
            f"**Variant `{chosen.name}`** (beyond the paper): {chosen.description}. "
            f"Settings: {_variant_settings(chosen)}. The paper's claims are judged on this chair.",
        ]
        write_json(out / "variant.json", chosen.to_dict())
    for case in cases:
        inputs = PAPER_CASES[case]
        runs: dict[str, RunResult] = {}
        for model, controller in PAIRS:
            log(f"case {case}: {model} + {controller} ...")
            runs[controller] = run_scenario(
                model, controller, **inputs, gains=gains.get(controller), config=config, **options
            )
            save_trajectory_npz(
                out / f"case{case}" / f"{controller}.npz",
                runs[controller].trajectory,
                runs[controller].final_state,
                {"model": model, "controller": controller},
            )
        runs_by_case[case] = runs
        summary[str(case)] = {c: r.metrics for c, r in runs.items()}
        figures = plot_case_figures(case, runs, out / f"case{case}", FIRST_FIGURE[case])
        qsmc_gains = gains.get("qsmc", get_controller("qsmc").default_gains)
        claims = evaluate_claims(
            case, runs["hsmc"], runs["qsmc"], inputs["omega_d"], pm_rho2=qsmc_gains.rho2
        )
        report += [
            f"## Case {case}: θ_b0 = {inputs['theta_b0']} rad, ω_d = {inputs['omega_d']} rad/s, "
            f"Δm_b = {inputs['delta_m_b']:+g} kg",
            "",
            *_claims_table(claims),
            "",
            *_metrics_table(runs),
            "",
            "Figures: " + ", ".join(f"[{p.name}](case{case}/{p.name})" for p in figures),
            "",
        ]
        if case == 2:
            report += _robustness_section(runs, inputs, gains, config, log, options)
    plot_overview(runs_by_case, out / "overview.png")
    write_json(out / "summary.json", summary)
    report += [
        f"Generated by `jaxchair reproduce` with jax {jax.__version__} in "
        f"{time.perf_counter() - start:.1f} s.",
        "",
    ]
    atomic_write_text(out / "report.md", "\n".join(report))
    return summary


def _robustness_section(
    runs: dict[str, RunResult],
    inputs: dict[str, float],
    gains: dict[str, Any],
    config: SimConfig,
    log: Callable[[str], None],
    options: dict[str, Any],
) -> list[str]:
    """Claim 8: Case 2 robustness, plus the mirror case Δm_b = −20 kg for context."""
    mirror_inputs = dict(inputs, delta_m_b=-inputs["delta_m_b"])
    mirror: dict[str, RunResult] = {}
    for model, controller in PAIRS:
        log(
            f"case 2 mirror (Δm_b = {mirror_inputs['delta_m_b']:+g} kg): {model} + {controller} ..."
        )
        mirror[controller] = run_scenario(
            model,
            controller,
            **mirror_inputs,
            gains=gains.get(controller),
            config=config,
            **options,
        )

    def outcome(r: RunResult) -> str:
        m = r.metrics
        if m["balanced"]:
            return f"balanced (max|θ_b| {m['max_abs_theta_b']:.3f} rad, max|θ_p| {m['max_abs_theta_p']:.3f} rad)"
        if m["fell"]:
            return f"fell at t = {m['t_fall']:.3f} s"
        return "did not fall but did not settle"

    holds = all(r.metrics["balanced"] for r in runs.values())
    verdict = "holds" if holds else "**does not hold**"
    return [
        "### Claim 8: both controllers are robust to the body-mass uncertainty (Section 5.2)",
        "",
        "| Δm_b | CM + HSMC | PM + QSMC |",
        "| --- | --- | --- |",
        f"| {inputs['delta_m_b']:+g} kg (the paper's Case 2) | {_cell(outcome(runs['hsmc']))} | {_cell(outcome(runs['qsmc']))} |",
        f"| {mirror_inputs['delta_m_b']:+g} kg (mirror, for context) | {_cell(outcome(mirror['hsmc']))} | {_cell(outcome(mirror['qsmc']))} |",
        "",
        f"Verdict: {verdict}. Criterion: `balanced` (SPEC) for both controllers with Δm_b = "
        f"{inputs['delta_m_b']:+g} kg. The paper reports both robust; under SPEC's reading "
        "(a plant with m_b = 68 kg, controllers that believe 48 kg) the simulation shows "
        + (
            "both balanced."
            if holds
            else "otherwise: a heavier rider than the controller assumes topples the chair."
        )
        + " The model was not altered to match the claim.",
        "",
    ]
