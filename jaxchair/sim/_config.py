"""Static settings of a simulation run (hashable, so jit can specialise on them)."""

from __future__ import annotations

import dataclasses
import math

from jaxchair._validate import integer, number

MAX_STEPS = 10**8
"""The most RK4 steps one run may take (T = 10^5 s at dt = 1 ms): past it, a mistyped T
or dt would start a run of days, or a trajectory larger than memory."""


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """How a run is integrated and judged (SPEC, "Simulation" and "Outcome").

    Arguments:
    - `T`: horizon in seconds (default 20 s; the paper gives none).
    - `dt`: RK4 step in seconds (default 1 ms).
    - `control_every`: the controller runs every this many steps and its torques are held
      in between (zero-order hold); 1 is a 1 kHz digital controller at dt = 1 ms.
    - `delay_periods`: measurement delay in whole control periods: at each control instant
      the controller reads the measurement taken `delay_periods` instants earlier (the
      initial measurement until that many periods have passed). 0 (default): no delay.
      Static, since it sets the size of the carried buffer of past measurements.
    - `theta_fall`: |θ_b| at which the chair has fallen (default π/2).
    - `theta_p_max`: the pendulum's allowed range, max |θ_p| (default π/2).
    - `balance_theta_b`, `balance_dtheta_b`: final |θ_b| and |θ̇_b| below which a run that
      did not fall counts as balanced (0.02 rad, 0.05 rad/s); `balance_theta_b` is also the
      band of `settling_time`.
    """

    T: float = 20.0
    dt: float = 1e-3
    control_every: int = 1
    delay_periods: int = 0
    theta_fall: float = math.pi / 2
    theta_p_max: float = math.pi / 2
    balance_theta_b: float = 0.02
    balance_dtheta_b: float = 0.05

    def __post_init__(self) -> None:
        for name in ("T", "dt", "theta_fall", "theta_p_max", "balance_theta_b", "balance_dtheta_b"):
            value = number(f"SimConfig.{name}", getattr(self, name), positive=True)
            object.__setattr__(self, name, value)  # NumPy scalars become plain floats
        for name, low in (("control_every", 1), ("delay_periods", 0)):
            value = integer(f"SimConfig.{name}", getattr(self, name), low=low)
            object.__setattr__(self, name, value)
        steps = self.T / self.dt
        if not steps <= MAX_STEPS:  # also catches inf (T = 1e300, dt = 1e-300)
            raise ValueError(
                f"SimConfig.T: T / dt = {self.T:g} / {self.dt:g} is {steps:.3g} steps; a run "
                f"may have at most {MAX_STEPS:.0e}"
            )
        if abs(steps - round(steps)) > 1e-6 * max(1.0, steps) or round(steps) < 1:
            raise ValueError(
                f"SimConfig.T: {self.T} s is not a whole number of dt = {self.dt} s steps"
            )
        if self.n_steps % self.control_every:
            raise ValueError(
                f"SimConfig.control_every: {self.n_steps} steps are not a whole number of "
                f"control periods of {self.control_every} steps"
            )
        periods = self.n_steps // self.control_every
        if self.delay_periods > periods:
            # The carried buffer holds delay_periods + 1 measurements: longer than the run
            # it is only memory (and the controller would never see a fresh measurement).
            raise ValueError(
                f"SimConfig.delay_periods: {self.delay_periods} is longer than the run's "
                f"{periods} control periods"
            )

    def delay_buffer_bytes(self, n_dof: int, itemsize: int) -> int:
        """Bytes of the carried buffer of delayed measurements of one run: `delay_periods`
        readings of `n_dof` coordinates and their rates."""
        return self.delay_periods * 2 * n_dof * itemsize

    @property
    def n_steps(self) -> int:
        return round(self.T / self.dt)
