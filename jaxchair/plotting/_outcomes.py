"""The categories a map colours each scenario by: the sweep verdicts (with `tracking` where
a dataset has it), and the tuning's split of balanced runs by the torque limits."""

from __future__ import annotations

from typing import Any

OUTCOMES = ("balanced", "upright, not settled", "pendulum overrun", "fell", "diverged")
# Light to dark, so the categories read in greyscale too.
OUTCOME_COLORS = ("#f7f7f7", "#fee08b", "#f46d43", "#8e0152", "#000000")
TRACKING_OUTCOMES = ("tracking", "balanced, not tracking", *OUTCOMES[1:])
"""The stability map's categories of a dataset with the `tracking` verdict (SPEC)."""
TRACKING_COLORS = ("#f7f7f7", "#d9e9f5", *OUTCOME_COLORS[1:])
TUNING_OUTCOMES = ("balanced within limits", "balanced, over a torque limit", *OUTCOMES[1:])
TUNING_COLORS = ("#f7f7f7", "#abd9e9", *OUTCOME_COLORS[1:])
TUNING_TRACKING_OUTCOMES = (
    "tracking within limits",
    "balanced, not tracking",
    *TUNING_OUTCOMES[1:],
)
"""The tuning maps' categories of a dataset with the `tracking` verdict: balanced within
limits split as the stability map splits balanced (`TRACKING_OUTCOMES`)."""
TUNING_TRACKING_COLORS = ("#f7f7f7", "#d9e9f5", *TUNING_COLORS[1:])


def has_tracking(ds: Any) -> bool:
    """Whether `ds` holds the `tracking` verdict (datasets written before it do not)."""
    return "tracking" in ds.data_vars


def outcome_codes(ds: Any, tracking: bool | None = None) -> Any:
    """One integer per scenario, by the first that applies from the worst: diverged, fell,
    pendulum overrun, upright but outside the balance band at T, balanced.

    Arguments:
    - `ds`: a sweep dataset.
    - `tracking`: split balanced into tracking (0) and balanced, not tracking (1), so the
      codes index `TRACKING_OUTCOMES`; default where `ds` has the verdict. Without it the
      codes index `OUTCOMES`: 0 balanced, 1 upright but not settled, 2 pendulum overrun,
      3 fell, 4 diverged.
    """
    tracking = has_tracking(ds) if tracking is None else tracking
    code = (~ds["balanced"]).astype(int)
    if tracking:
        code = (code + 1).where(~ds["tracking"], 0)
    base = int(tracking)
    code = code.where(~ds["pendulum_overrun"], base + 2)
    code = code.where(~ds["fell"], base + 3)
    return code.where(~ds["diverged"], base + 4)


def limit_outcomes(tracking: bool) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The names and colours `limit_outcome_codes` indexes, with `tracking` or without."""
    if tracking:
        return TUNING_TRACKING_OUTCOMES, TUNING_TRACKING_COLORS
    return TUNING_OUTCOMES, TUNING_COLORS


def limit_outcome_codes(ds: Any, tau_w_max: float, tau_p_max: float, tracking: bool = False) -> Any:
    """`TUNING_OUTCOMES` codes per scenario: 0 balanced within the torque limits (peak
    |τ_w| ≤ `tau_w_max`, |τ_p| ≤ `tau_p_max`), 1 balanced over a limit, then
    `outcome_codes` + 1 (upright not settled, pendulum overrun, fell, diverged).

    Arguments:
    - `ds`: a sweep dataset; `tau_w_max`, `tau_p_max`: the limits (N·m).
    - `tracking`: split balanced within limits into tracking (0) and balanced, not
      tracking (1), every later code one up, so the codes index `TUNING_TRACKING_OUTCOMES`
      (`ds` must hold the verdict).
    """
    over = (ds["peak_abs_tau_w"] > tau_w_max) | (ds["peak_abs_tau_p"] > tau_p_max)
    codes = outcome_codes(ds, tracking=False) + 1
    codes = codes.where(~(ds["balanced"] & ~over), 0)
    if tracking:
        codes = (codes + 1).where(~(ds["tracking"] & (codes == 0)), 0)
    return codes
