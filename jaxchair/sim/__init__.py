"""The closed loop: RK4 with a zero-order-hold digital controller, metrics, realism options.

- `closed_loop`, `simulate` (`sim/_loop.py`); `Scenario`, `make_scenario`, `PAPER_CASES`,
  `cast_floats`, `check_pairing` (`sim/_scenario.py`).
- `rk4_step`, `plant_step` (`sim/_rk4.py`).
- `build_run`: the one scenario builder, from options by name to a run's scenario, gains
  and `Stages`; `stages_of`: the one rule for which realism stages a run compiles in
  (`sim/_build.py`).
- `SimConfig`: how a run is integrated and judged (`sim/_config.py`).
- `Metrics`: what a run reports (`sim/_metrics.py`); `input_validity`: whether a run's
  inputs, traced or not, are a physical chair, its `invalid_input` (`sim/_validity.py`).
- The realism options, one role a module: `Realism`, every option beyond the paper by
  its one name, the codec to and from tables (`sim/_realism.py`); the names and units
  (`sim/_names.py`); their rules and checks, `REALISM_RULES`, `check_realism`,
  `check_push_timing` (`sim/_checks.py`); the objects the loop runs, `Actuators`,
  `Sensing`, `Push`, and `realism_objects`, the factory from names to them
  (`sim/_objects.py`).
- The sensor and actuator paths as chains of small stages, optax-style `(init, apply)`
  pairs: `Stage`, `Tick`, `chain`, `stateless`, and the factories `noise`, `delay`,
  `saturation`, `lag` (its output a `Drive`); `sensor_path`, `actuator_path` are a
  scenario's own chains, and `closed_loop(..., sensor=, actuator=)` takes a user's
  (`sim/_paths.py`).
"""

from jaxchair.sim._build import (
    SCENARIO_INPUTS,
    STAGE_NAMES,
    BuiltRun,
    Stages,
    build_run,
    stages_of,
)
from jaxchair.sim._checks import REALISM_RULES, check_push_timing, check_realism, short_pushes
from jaxchair.sim._config import SimConfig
from jaxchair.sim._loop import SimCarry, SimResult, Simulator, closed_loop, simulate
from jaxchair.sim._metrics import (
    ACCUMULATED_NAMES,
    METRIC_FLAG_MEANINGS,
    METRIC_LONG_NAMES,
    METRIC_NAMES,
    METRIC_NAN_MISSING,
    METRIC_UNITS,
    TRACKING_ABS,
    TRACKING_REL,
    Metrics,
    metrics_finalize,
    metrics_init,
    metrics_to_python,
    metrics_update,
    verdict_margins,
    void_invalid,
)
from jaxchair.sim._names import (
    ACTUATOR_NAMES,
    NOISE_NAMES,
    PUSH_NAMES,
    REALISM_FIELDS,
    REALISM_LONG_NAMES,
    REALISM_UNITS,
)
from jaxchair.sim._objects import (
    Actuators,
    Push,
    RealismObjects,
    Sensing,
    push_at,
    realism_objects,
    sensing_key,
)
from jaxchair.sim._paths import (
    Drive,
    Stage,
    Tick,
    actuator_path,
    chain,
    delay,
    lag,
    noise,
    saturation,
    sensor_path,
    stateless,
)
from jaxchair.sim._realism import Realism
from jaxchair.sim._rk4 import plant_step, rk4_step
from jaxchair.sim._scenario import PAPER_CASES, Scenario, cast_floats, check_pairing, make_scenario
from jaxchair.sim._validity import input_validity

__all__ = [
    "ACCUMULATED_NAMES",
    "METRIC_LONG_NAMES",
    "METRIC_NAN_MISSING",
    "METRIC_UNITS",
    "metrics_init",
    "metrics_update",
    "ACTUATOR_NAMES",
    "METRIC_FLAG_MEANINGS",
    "METRIC_NAMES",
    "NOISE_NAMES",
    "PAPER_CASES",
    "PUSH_NAMES",
    "REALISM_FIELDS",
    "REALISM_LONG_NAMES",
    "REALISM_RULES",
    "REALISM_UNITS",
    "SCENARIO_INPUTS",
    "STAGE_NAMES",
    "TRACKING_ABS",
    "TRACKING_REL",
    "Actuators",
    "BuiltRun",
    "Drive",
    "Metrics",
    "Push",
    "Realism",
    "RealismObjects",
    "Scenario",
    "Sensing",
    "SimCarry",
    "SimConfig",
    "SimResult",
    "Simulator",
    "Stage",
    "Stages",
    "Tick",
    "actuator_path",
    "build_run",
    "cast_floats",
    "chain",
    "check_pairing",
    "check_push_timing",
    "check_realism",
    "closed_loop",
    "delay",
    "input_validity",
    "lag",
    "make_scenario",
    "metrics_finalize",
    "metrics_to_python",
    "noise",
    "plant_step",
    "push_at",
    "realism_objects",
    "rk4_step",
    "saturation",
    "sensing_key",
    "sensor_path",
    "short_pushes",
    "simulate",
    "stages_of",
    "stateless",
    "verdict_margins",
    "void_invalid",
]
