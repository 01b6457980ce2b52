"""The model registry: `register_model` adds a factory by name, refuses a name taken."""

import pytest

import jaxchair as jc
from jaxchair.physics import MODELS, register_model


@pytest.fixture
def registry():
    """The registry as it was, restored after the test (other tests see the built-ins)."""
    before = dict(MODELS)
    yield MODELS
    MODELS.clear()
    MODELS.update(before)


def test_built_in_models_are_registered_by_their_modules():
    assert MODELS["conventional"] is jc.conventional
    assert MODELS["pendulum"] is jc.pendulum


def test_register_model_adds_a_factory_get_model_finds(registry):
    @register_model("stiff_conventional")
    def stiff(motor_reaction: bool = False):
        return jc.conventional(motor_reaction=motor_reaction)._replace(name="stiff_conventional")

    assert stiff is registry["stiff_conventional"]  # the decorator returns the factory
    model = jc.get_model("stiff_conventional", motor_reaction=True)
    assert model.name == "stiff_conventional" and model.motor_reaction


def test_register_model_refuses_a_duplicate_name(registry):
    with pytest.raises(ValueError, match=r"'pendulum' is already registered.*pendulum\.pendulum"):

        @register_model("pendulum")
        def impostor(motor_reaction: bool = False):
            return jc.conventional(motor_reaction=motor_reaction)

    assert registry["pendulum"] is jc.pendulum  # the first registration stands


def test_get_model_refuses_a_model_not_named_as_registered(registry):
    @register_model("renamed")
    def renamed(motor_reaction: bool = False):
        return jc.conventional(motor_reaction=motor_reaction)  # still named "conventional"

    with pytest.raises(ValueError, match=r"registered as 'renamed' returned a Model named"):
        jc.get_model("renamed")
