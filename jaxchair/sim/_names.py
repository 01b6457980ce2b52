"""The realism options' names: one vocabulary for the codec, the checks and the objects.

Each per-run magnitude has one name (a sweep axis, a `[realism]` key, a command-line flag,
a dataset variable) and one field of the object the loop runs (`OBJECT_FIELDS`).
"""

from __future__ import annotations

ACTUATOR_NAMES: tuple[str, ...] = ("tau_w_max", "tau_p_max", "motor_lag")
"""Sweep / CLI names of the `Actuators` fields (`motor_lag` is `Actuators.lag`)."""

NOISE_NAMES: tuple[str, ...] = (
    "noise_theta_b",
    "noise_theta_w",
    "noise_theta_p",
    "noise_dtheta_b",
    "noise_dtheta_w",
    "noise_dtheta_p",
)
"""The `Sensing` standard deviations, one per state the controller reads."""

PUSH_NAMES: tuple[str, ...] = ("push_force", "push_start", "push_duration")
"""The `Push` fields: a horizontal force on the body's CoG, its start and its duration."""

REALISM_FIELDS: tuple[str, ...] = ACTUATOR_NAMES + NOISE_NAMES + PUSH_NAMES
"""The per-run realism magnitudes, by name: sweepable, and per scenario under `vmap`."""

OBJECT_FIELDS: dict[str, dict[str, str]] = {
    "Actuators": {"tau_w_max": "tau_w_max", "tau_p_max": "tau_p_max", "lag": "motor_lag"},
    "Sensing": {name: name for name in NOISE_NAMES},
    "Push": {"force": "push_force", "start": "push_start", "duration": "push_duration"},
}
"""Each object's fields and the magnitude each one holds: object -> {field: name}."""

REALISM_UNITS = {
    "tau_w_max": "N m",
    "tau_p_max": "N m",
    "motor_lag": "s",
    "noise_theta_b": "rad",
    "noise_theta_w": "rad",
    "noise_theta_p": "rad",
    "noise_dtheta_b": "rad/s",
    "noise_dtheta_w": "rad/s",
    "noise_dtheta_p": "rad/s",
    "push_force": "N",
    "push_start": "s",
    "push_duration": "s",
}
"""Each magnitude's unit (the dataset's `units`, the flags' help)."""

REALISM_LONG_NAMES = {
    "tau_w_max": "wheel torque limit τ_w,max",
    "tau_p_max": "pendulum torque limit τ_p,max",
    "motor_lag": "motor time constant T_m",
    **{name: f"measurement noise std of {name[6:]}" for name in NOISE_NAMES},
    "push_force": "push: horizontal force on the body's CoG",
    "push_start": "push: start time",
    "push_duration": "push: duration",
}
"""Each magnitude's description (the dataset's `long_name`, the flags' help)."""
