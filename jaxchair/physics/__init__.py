"""The plant: physical parameters (Table 2) and the two wheelchair models of Section 3.

- `conventional()`: the 2-DOF chair of Section 3.1 (`physics/conventional.py`).
- `pendulum()`: the 3-DOF chair with the pendulum-like mass, Section 3.2 and Appendix A
  (`physics/pendulum.py`).
- `Model`, `ChairState`: the protocol both follow, and their state (`physics/_model.py`).
- `register_model`, `get_model`, `MODELS`: the models by name; each model module registers
  its factory with the decorator, as the controllers do (`physics/_registry.py`).
- Beyond the paper (SPEC): `slope` and `lean` parameters, world-frame `positions`, and
  `push_force`, a push's generalized forces (`physics/_world.py`).
"""

from jaxchair.physics._model import (
    ChairState,
    Model,
    RigidBody,
    forward_dynamics,
    kinematic_energies,
    lagrangian_terms,
    push_force,
    total_energy,
)
from jaxchair.physics._params import (
    PARAM_NAMES,
    PARAM_UNITS,
    TABLE_2,
    WORLD_PARAMS,
    Desired,
    PhysicalParams,
    Reference,
    desired_at,
    flat_world,
    is_flat,
    perturbed,
)
from jaxchair.physics._registry import MODELS, get_model, register_model
from jaxchair.physics.conventional import conventional, conventional_terms
from jaxchair.physics.pendulum import pendulum, pendulum_terms

__all__ = [
    "flat_world",
    "is_flat",
    "MODELS",
    "PARAM_NAMES",
    "PARAM_UNITS",
    "TABLE_2",
    "ChairState",
    "Desired",
    "Model",
    "PhysicalParams",
    "Reference",
    "RigidBody",
    "WORLD_PARAMS",
    "conventional",
    "conventional_terms",
    "desired_at",
    "forward_dynamics",
    "get_model",
    "kinematic_energies",
    "lagrangian_terms",
    "pendulum",
    "pendulum_terms",
    "perturbed",
    "push_force",
    "register_model",
    "total_energy",
]
