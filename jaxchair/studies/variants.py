"""Named sets of realism options for `jaxchair reproduce --variant NAME` (plain data).

A variant re-runs the paper's Section 5 on a less ideal chair; the paper's own
reproduction (no variant) is unchanged. A variant is a `Realism` (actuators, noise,
plant-only changes, motor reaction) and the control period and delay of a `SimConfig`:
the same options, by the same names, that every command takes.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from jaxchair.sim import Realism, SimConfig


@dataclasses.dataclass(frozen=True)
class Variant:
    """A named set of realism options.

    Arguments:
    - `name`: the `--variant` name.
    - `description`: one line for the report.
    - `realism`: the options of the chair (`Realism`); default the paper's ideal chair.
    - `config`: the control period and measurement delay (`SimConfig.control_every`,
      `delay_periods`); the horizon and step come from the command.
    """

    name: str
    description: str
    realism: Realism = Realism()
    config: SimConfig = SimConfig()

    def to_dict(self) -> dict[str, Any]:
        """Name, description, and the options that differ from the paper's, by name."""
        ideal = SimConfig()
        timing = {
            k: getattr(self.config, k)
            for k in ("control_every", "delay_periods")
            if getattr(self.config, k) != getattr(ideal, k)
        }
        return {
            "name": self.name,
            "description": self.description,
            **self.realism.to_dict(),
            **timing,
        }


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
_DELAY = SimConfig(control_every=5, delay_periods=1)
_FRICTION = {"b_w": 0.05, "b_p": 0.02}

VARIANTS: dict[str, Variant] = {
    v.name: v
    for v in (
        Variant(
            "saturated",
            "torque limits |τ_w| ≤ 60 N·m, |τ_p| ≤ 10 N·m",
            Realism(**_SATURATED),
        ),
        Variant("lagged", "first-order motor lag T_m = 10 ms", Realism(**_LAGGED)),
        Variant(
            "noisy",
            "Gaussian measurement noise: θ 0.002 rad (θ_w 0.001), θ̇_b 0.02, θ̇_w and θ̇_p 0.05 rad/s",
            Realism(**_NOISE),
        ),
        Variant(
            "delayed",
            "200 Hz controller (every 5 steps) reading the measurement one period (5 ms) old",
            config=_DELAY,
        ),
        Variant(
            "friction",
            "viscous friction b_w = 0.05 N·m·s/rad (axle), b_p = 0.02 (pendulum joint), plant only",
            Realism(plant_deltas=_FRICTION),
        ),
        Variant(
            "motor_reaction",
            "the wheel motor's reaction torque acts on the body (SPEC option)",
            Realism(motor_reaction=True),
        ),
        Variant(
            "realistic",
            "all of the above together",
            Realism(**_SATURATED, **_LAGGED, **_NOISE, plant_deltas=_FRICTION, motor_reaction=True),
            config=_DELAY,
        ),
    )
}
"""The variants of `jaxchair reproduce --variant NAME`, by name."""
