"""jaxchair: a JAX simulator for robustness studies of a two-wheeled robotic wheelchair.

Models, controllers and the integrator are pure functions over pytrees; apply `jax.jit`
and `jax.vmap` at the edge. The library keeps the caller's dtype: enable float64 with
`jax.config.update("jax_enable_x64", True)` for numbers quoted against SPEC.
"""

from ._config import SimConfig
from ._controllers import (
    CONTROLLERS,
    DEFAULT_MODEL,
    Controller,
    HSMCGains,
    QSMCGains,
    get_controller,
    hsmc,
    qsmc,
    register_controller,
    smooth_sign,
)
from ._metrics import METRIC_NAMES, Metrics, metrics_to_python
from ._models import (
    MODELS,
    ChairState,
    Model,
    conventional,
    conventional_terms,
    forward_dynamics,
    get_model,
    lagrangian_terms,
    pendulum,
    pendulum_terms,
    total_energy,
)
from ._params import (
    PARAM_NAMES,
    PARAM_UNITS,
    TABLE_2,
    PhysicalParams,
    Reference,
    desired_at,
    perturbed,
)
from ._plots import (
    OUTCOMES,
    outcome_codes,
    plot_metric_map,
    plot_stability_map,
    sweep_summary_lines,
    write_sweep_figures,
)
from ._realism import ACTUATOR_NAMES, NOISE_NAMES, Actuators, Sensing, sensing_key
from ._simulate import (
    PAPER_CASES,
    Scenario,
    SimCarry,
    SimResult,
    Simulator,
    cast_floats,
    closed_loop,
    make_scenario,
    plant_step,
    rk4_step,
    simulate,
)
from ._sweep import load_dataset, run_sweep, sample_points, save_dataset, spec_of
from ._sweep_spec import GridAxis, RandomAxis, SweepSpec, load_spec_toml
from ._variants import VARIANTS, Variant

__version__ = "0.1.0"

__all__ = [
    "CONTROLLERS",
    "DEFAULT_MODEL",
    "METRIC_NAMES",
    "MODELS",
    "OUTCOMES",
    "PAPER_CASES",
    "PARAM_NAMES",
    "PARAM_UNITS",
    "TABLE_2",
    "ChairState",
    "GridAxis",
    "RandomAxis",
    "SweepSpec",
    "Controller",
    "HSMCGains",
    "Metrics",
    "Model",
    "PhysicalParams",
    "QSMCGains",
    "Reference",
    "Scenario",
    "SimCarry",
    "SimConfig",
    "SimResult",
    "Simulator",
    "cast_floats",
    "closed_loop",
    "conventional",
    "conventional_terms",
    "desired_at",
    "forward_dynamics",
    "get_controller",
    "get_model",
    "hsmc",
    "lagrangian_terms",
    "load_dataset",
    "load_spec_toml",
    "outcome_codes",
    "plot_metric_map",
    "plot_stability_map",
    "run_sweep",
    "sample_points",
    "save_dataset",
    "spec_of",
    "sweep_summary_lines",
    "write_sweep_figures",
    "make_scenario",
    "metrics_to_python",
    "pendulum",
    "pendulum_terms",
    "perturbed",
    "plant_step",
    "qsmc",
    "register_controller",
    "rk4_step",
    "simulate",
    "smooth_sign",
    "total_energy",
    "ACTUATOR_NAMES",
    "NOISE_NAMES",
    "VARIANTS",
    "Actuators",
    "Sensing",
    "Variant",
    "sensing_key",
]
