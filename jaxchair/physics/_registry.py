"""The models by name."""

from __future__ import annotations

from collections.abc import Callable

from jaxchair.physics._model import Model
from jaxchair.physics.conventional import conventional
from jaxchair.physics.pendulum import pendulum

MODELS: dict[str, Callable[..., Model]] = {"conventional": conventional, "pendulum": pendulum}
"""Model factories by name."""


def get_model(name: str, motor_reaction: bool = False) -> Model:
    """Model by name (`"conventional"` or `"pendulum"`)."""
    if name not in MODELS:
        raise ValueError(f"unknown model {name!r}; choose one of {sorted(MODELS)}")
    return MODELS[name](motor_reaction=motor_reaction)
