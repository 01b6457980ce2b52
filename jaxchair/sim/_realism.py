"""Every option beyond the paper's ideal chair, by its one name: `Realism`, the codec.

`Realism` is plain data with the names of `jaxchair.sim._names` (the sweep axes, the
`[realism]` keys of a spec file, the command-line flags, the dataset's variables):
`from_dict` reads a table of them, `to_dict` writes the options that differ from the
paper's, `objects` makes what the loop runs (`realism_objects`). The options' other roles
have one module each: their names (`_names`), their rules and checks (`_checks`), the
objects the loop runs and the factory that makes them (`_objects`), and the stages'
arithmetic (`_paths`).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from jaxchair._validate import MAX_SEED, boolean, integer, numbers, table
from jaxchair.physics import PARAM_NAMES
from jaxchair.sim._checks import (
    realism_number,
)
from jaxchair.sim._names import (
    ACTUATOR_NAMES,
    NOISE_NAMES,
    PUSH_NAMES,
    REALISM_FIELDS,
)
from jaxchair.sim._objects import (
    RealismObjects,
    realism_objects,
    sensing_key,
)


@dataclasses.dataclass(frozen=True)
class Realism:
    """Every departure from the paper's ideal chair that a run can take, by its one name.

    Plain data (JSON-exact, the same names as the sweep axes, the TOML keys and the command
    line's flags); `realism_objects` turns it into what the closed loop runs. The control
    period and the measurement delay are `SimConfig`'s (they set the compiled loop).

    Arguments:
    - `tau_w_max`, `tau_p_max`: torque limits in N·m (`inf`: none).
    - `motor_lag`: motor time constant T_m in s (0: none).
    - `noise_theta_b`, ..., `noise_dtheta_p`: measurement-noise standard deviations.
    - `push_force`, `push_start`, `push_duration`: pushes on the body's CoG (`Push`): a
      number each (one pulse) or equal-length tuples (several pulses; a swept push name
      sets that field of every pulse). No push while `push_force` is 0.
    - `noise_seed`: run i's noise key is `sensing_key(noise_seed, i)`.
    - `motor_reaction`: the wheel motor's reaction torque acts on the body (SPEC option).
    - `plant_deltas`: additive plant-only parameter changes, e.g. `{"b_w": 0.05}` (friction
      the controllers do not know of).
    """

    tau_w_max: float = math.inf
    tau_p_max: float = math.inf
    motor_lag: float = 0.0
    noise_theta_b: float = 0.0
    noise_theta_w: float = 0.0
    noise_theta_p: float = 0.0
    noise_dtheta_b: float = 0.0
    noise_dtheta_w: float = 0.0
    noise_dtheta_p: float = 0.0
    push_force: float | tuple[float, ...] = 0.0
    push_start: float | tuple[float, ...] = 0.0
    push_duration: float | tuple[float, ...] = 0.0
    noise_seed: int = 0
    motor_reaction: bool = False
    plant_deltas: dict[str, float] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in PUSH_NAMES:
            object.__setattr__(self, name, realism_number(name, getattr(self, name)))
        lengths = {len(v) for n in PUSH_NAMES if isinstance(v := getattr(self, n), tuple)}
        if len(lengths) > 1:
            raise ValueError(
                f"realism: push_force, push_start, push_duration list one value per pulse: "
                f"lengths {sorted(lengths)} differ"
            )
        for name in ACTUATOR_NAMES + NOISE_NAMES:
            object.__setattr__(self, name, realism_number(name, getattr(self, name)))
        object.__setattr__(
            self, "noise_seed", integer("realism: noise_seed", self.noise_seed, high=MAX_SEED)
        )
        object.__setattr__(
            self, "motor_reaction", boolean("realism: motor_reaction", self.motor_reaction)
        )
        deltas = numbers(
            "realism: plant_deltas", table("realism: plant_deltas", self.plant_deltas, PARAM_NAMES)
        )
        object.__setattr__(self, "plant_deltas", deltas)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> Realism:
        """The `Realism` of a table of option names (a TOML or JSON document, a CLI's
        flags); an unknown name is refused, naming the known ones."""
        known = [f.name for f in dataclasses.fields(cls)]
        return cls(**table("realism", values, known))

    def to_dict(self) -> dict[str, Any]:
        """The options that differ from the paper's chair, by name (`from_dict` inverts it)."""
        ideal = Realism()
        return {
            f.name: getattr(self, f.name)
            for f in dataclasses.fields(self)
            if getattr(self, f.name) != getattr(ideal, f.name)
        }

    @property
    def magnitudes(self) -> dict[str, float]:
        """The per-run magnitudes that are set (actuators, noise), by name: what a sweep's
        `fixed` table takes."""
        return {n: v for n, v in self.to_dict().items() if n in REALISM_FIELDS}

    @property
    def has_actuators(self) -> bool:
        return any(n in ACTUATOR_NAMES for n in self.magnitudes)

    @property
    def has_noise(self) -> bool:
        return any(n in NOISE_NAMES for n in self.magnitudes)

    @property
    def has_push(self) -> bool:
        return "push_force" in self.magnitudes

    def objects(self, index: Any = 0) -> RealismObjects:
        """`(actuators, sensing, push)` of run `index` (its noise key), `None` where off."""
        key = sensing_key(self.noise_seed, index) if self.has_noise else None
        return realism_objects(
            self.magnitudes, self.has_actuators, self.has_noise, key, push=self.has_push
        )
