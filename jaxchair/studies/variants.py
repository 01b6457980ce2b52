"""Named sets of realism options for `jaxchair reproduce --variant NAME` (plain data).

A variant re-runs the paper's Section 5 on a less ideal chair; the paper's own
reproduction (no variant) is unchanged. Each setting is one of the options every command
accepts (see README, "Beyond the paper"): `actuators` (`Actuators` fields, with `lag` as
`motor_lag`), `noise` (`Sensing` stds), `control_every` and `delay_periods` (`SimConfig`),
`plant_deltas` (plant-only parameter changes, e.g. friction the controllers do not know
of) and `motor_reaction` (the plant option of SPEC).

This module imports nothing heavy, so the command line can list the names.
"""

from __future__ import annotations

import dataclasses
from typing import Any


@dataclasses.dataclass(frozen=True)
class Variant:
    """A named set of realism options.

    Arguments:
    - `name`: the `--variant` name.
    - `description`: one line for the report.
    - `actuators`: `tau_w_max`, `tau_p_max` (N·m), `motor_lag` (s); empty: ideal actuators.
    - `noise`: `noise_theta_b`, ... `noise_dtheta_p` (stds); empty: perfect sensing.
    - `seed`: noise seed (`sensing_key(seed, 0)` for every run).
    - `control_every`, `delay_periods`: control period in steps, delay in periods.
    - `plant_deltas`: additive plant-only parameter changes, e.g. `{"b_w": 0.2}`.
    - `motor_reaction`: the wheel motor's reaction torque acts on the body.
    """

    name: str
    description: str
    actuators: dict[str, float] = dataclasses.field(default_factory=dict)
    noise: dict[str, float] = dataclasses.field(default_factory=dict)
    seed: int = 0
    control_every: int = 1
    delay_periods: int = 0
    plant_deltas: dict[str, float] = dataclasses.field(default_factory=dict)
    motor_reaction: bool = False

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


_SATURATED = {"tau_w_max": 60.0, "tau_p_max": 10.0}
_LAGGED = {"motor_lag": 0.01}
_NOISE = {
    "noise_theta_b": 0.002,
    "noise_theta_w": 0.001,
    "noise_theta_p": 0.002,
    "noise_dtheta_b": 0.02,
    "noise_dtheta_w": 0.05,
    "noise_dtheta_p": 0.05,
}
_DELAY = {"control_every": 5, "delay_periods": 1}
_FRICTION = {"b_w": 0.05, "b_p": 0.02}

VARIANTS: dict[str, Variant] = {
    v.name: v
    for v in (
        Variant(
            "saturated",
            "torque limits |τ_w| ≤ 60 N·m, |τ_p| ≤ 10 N·m",
            actuators=_SATURATED,
        ),
        Variant("lagged", "first-order motor lag T_m = 10 ms", actuators=_LAGGED),
        Variant(
            "noisy",
            "Gaussian measurement noise: θ 0.002 rad (θ_w 0.001), θ̇_b 0.02, θ̇_w and θ̇_p 0.05 rad/s",
            noise=_NOISE,
        ),
        Variant(
            "delayed",
            "200 Hz controller (every 5 steps) reading the measurement one period (5 ms) old",
            **_DELAY,
        ),
        Variant(
            "friction",
            "viscous friction b_w = 0.05 N·m·s/rad (axle), b_p = 0.02 (pendulum joint), plant only",
            plant_deltas=_FRICTION,
        ),
        Variant(
            "motor_reaction",
            "the wheel motor's reaction torque acts on the body (SPEC option)",
            motor_reaction=True,
        ),
        Variant(
            "realistic",
            "all of the above together",
            actuators={**_SATURATED, **_LAGGED},
            noise=_NOISE,
            plant_deltas=_FRICTION,
            motor_reaction=True,
            **_DELAY,
        ),
    )
}
"""The variants of `jaxchair reproduce --variant NAME`, by name."""
