"""The models by name: each model module registers its factory with `register_model`,
as the controllers do with `register_controller`; importing `jaxchair.physics` imports
both built-in models, so `MODELS` holds them."""

from __future__ import annotations

from collections.abc import Callable

from jaxchair.physics._model import Model

MODELS: dict[str, Callable[..., Model]] = {}
"""Model factories by name, filled by `register_model`."""


def register_model(name: str) -> Callable[[Callable[..., Model]], Callable[..., Model]]:
    """Decorator: register a model factory under `name`.

    The factory takes the keyword `motor_reaction` (as `get_model` passes it) and returns
    a `Model` whose `name` is `name` (`get_model` checks). A name can be registered once:
    a second model under a name already taken is refused (a `ValueError` naming both
    factories), so one model never silently replaces another.

    Arguments:
    - `name`: the registry name, what `get_model`, a controller's `model` and the command
      line's specs use.
    """

    def wrap(factory: Callable[..., Model]) -> Callable[..., Model]:
        if name in MODELS:
            old = MODELS[name]
            raise ValueError(
                f"register_model: a model named {name!r} is already registered "
                f"({old.__module__}.{old.__qualname__}); cannot register "
                f"{factory.__module__}.{factory.__qualname__} under the same name"
            )
        MODELS[name] = factory
        return factory

    return wrap


def get_model(name: str, motor_reaction: bool = False) -> Model:
    """Model by registry name (`"conventional"`, `"pendulum"`, or one added by
    `register_model`)."""
    if name not in MODELS:
        raise ValueError(f"unknown model {name!r}; choose one of {sorted(MODELS)}")
    model = MODELS[name](motor_reaction=motor_reaction)
    if model.name != name:  # controllers pair with a model by this name (`Controller.model`)
        raise ValueError(
            f"the model factory registered as {name!r} returned a Model named "
            f"{model.name!r}; a model's name must be its registry name"
        )
    return model
