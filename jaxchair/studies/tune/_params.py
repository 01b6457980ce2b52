"""What a search moves: the parameterization of a controller's gains as one flat vector.

Every search (`tune`'s optimizer and estimators, `cmaes_search`, `evosax_search`) works on
a 1-D float vector `x`; a parameterization maps gains to `x` and back, and says how a
history record writes the gains.

- `LogGains(names)`: the log of the named scalar gains (the default: gains stay positive
  and a step changes each by a relative amount), through `log_gains` / `gains_from_log`.
- `FlatParams()`: every float leaf of any gains pytree (a policy's weight arrays),
  flattened with `ravel_pytree`, in the gains' own units.
- `NetworkParams()`: a policy's network weights only, raveled; its base law's weights
  (the LQI's, which must stay > 0) stay as the starting gains'. `TuneJob` chooses it for a
  policy controller. A history record writes the weights only where the search validated
  (the only records that can be kept as best), elsewhere a checksum.

Every parameterization has `record(gains, full)`; `full=False` (a record that is not
validated) may give a shorter record that `from_record` need not read.
"""

from __future__ import annotations

import dataclasses
import hashlib
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax.flatten_util import ravel_pytree

from jaxchair.control import Controller, is_policy
from jaxchair.io import gains_to_dict
from jaxchair.studies.tune._gains import gains_from_log, log_gains


@dataclasses.dataclass(frozen=True)
class LogGains:
    """The log of the scalar gains named in `names` (default all of the controller's).

    Arguments:
    - `names`: the gains tuned; the others stay at the starting gains' values.
    """

    names: tuple[str, ...] | None = None

    def resolve(self, controller: Controller) -> LogGains:
        """This parameterization with `names` filled in (all the controller's gains)."""
        names = controller.gain_names if self.names is None else tuple(self.names)
        return LogGains(names)

    def init(self, controller: Controller, gains: Any) -> Array:
        """`x` of `gains`: their logs (each tuned gain must be > 0)."""
        return log_gains(controller, gains, self.names)

    def gains(self, controller: Controller, base: Any, x: Array) -> Any:
        """`base` with the tuned gains replaced by `exp(x)` (traceable)."""
        return gains_from_log(controller, base, self.names, x)

    def record(self, gains: Any, full: bool = True) -> dict[str, Any]:
        """The gains as a history record (and a gains file) writes them: `{name: float}`."""
        return gains_to_dict(gains)

    def from_record(self, controller: Controller, base: Any, doc: dict[str, Any]) -> Any:
        """The gains pytree of a record's `gains` (`record`'s inverse)."""
        return controller.make_gains(**doc)


@dataclasses.dataclass(frozen=True)
class FlatParams:
    """Every float leaf of the gains pytree, raveled into one vector (no log, no names).

    For gains that are arrays (a neural-network policy's weights) or any pytree of floats;
    a history record writes them as `{"flat": [...]}` and `TuneResult.gains` is the pytree.
    """

    def resolve(self, controller: Controller) -> FlatParams:
        """Itself: nothing to fill in."""
        return self

    def init(self, controller: Controller, gains: Any) -> Array:
        """`x` of `gains`: their leaves, raveled."""
        return ravel_pytree(gains)[0]

    def gains(self, controller: Controller, base: Any, x: Array) -> Any:
        """`x` as a pytree shaped like `base` (traceable)."""
        unravel = ravel_pytree(base)[1]
        # Leaves take x's dtype: a search in float64 over float32 weights keeps float64.
        leaves, treedef = jax.tree_util.tree_flatten(unravel(x))
        return jax.tree_util.tree_unflatten(treedef, [jnp.asarray(v, x.dtype) for v in leaves])

    def record(self, gains: Any, full: bool = True) -> dict[str, Any]:
        """`{"flat": [...]}`: the raveled leaves as floats (JSON)."""
        flat = ravel_pytree(gains)[0]
        return {"flat": [float(v) for v in np.asarray(flat)]}

    def from_record(self, controller: Controller, base: Any, doc: dict[str, Any]) -> Any:
        """The gains pytree of a record's `{"flat": [...]}`."""
        return self.gains(controller, base, jnp.asarray(np.asarray(doc["flat"], np.float64)))


@dataclasses.dataclass(frozen=True)
class NetworkParams:
    """A policy's network weights, raveled into one vector (in their own units); the base
    law's weights (`q_*`, `r_*`: the LQI's, which must stay > 0) stay as the starting gains'.

    A record writes the weights as `{"network": [...]}` where `full` (the validated records,
    the only ones a search keeps as best), else their checksum `{"network_sha256": HEX}`:
    a 60-step history holds a dozen weight vectors, not sixty.
    """

    def resolve(self, controller: Controller) -> NetworkParams:
        """Itself, for a policy controller; `ValueError` for any other."""
        if not is_policy(controller):
            raise ValueError(
                f"NetworkParams: controller {controller.name!r} is not a policy (no network)"
            )
        return self

    def init(self, controller: Controller, gains: Any) -> Array:
        """`x` of `gains`: the network's arrays, raveled."""
        return ravel_pytree(gains.network)[0]

    def gains(self, controller: Controller, base: Any, x: Array) -> Any:
        """`base` with its network's weights taken from `x` (traceable)."""
        unravel = ravel_pytree(base.network)[1]
        # Leaves take x's dtype: a search in float64 over float32 weights keeps float64.
        net_leaves, net_def = jax.tree_util.tree_flatten(unravel(x))
        network = jax.tree_util.tree_unflatten(
            net_def, [jnp.asarray(v, x.dtype) for v in net_leaves]
        )
        # Unflatten, not the constructor: under jit the weights are tracers, and the
        # constructor already checked `base`.
        leaves = []
        for f in dataclasses.fields(base):
            leaves += jax.tree_util.tree_leaves(
                network if f.name == "network" else getattr(base, f.name)
            )
        return jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(base), leaves)

    def record(self, gains: Any, full: bool = True) -> dict[str, Any]:
        """`{"network": [...]}` (the raveled weights as floats) or, not `full`, their
        checksum `{"network_sha256": HEX}` (of the float64 bytes)."""
        flat = np.asarray(ravel_pytree(gains.network)[0], np.float64)
        if not full:
            return {"network_sha256": hashlib.sha256(flat.tobytes()).hexdigest()[:16]}
        return {"network": [float(v) for v in flat]}

    def from_record(self, controller: Controller, base: Any, doc: dict[str, Any]) -> Any:
        """The gains of a full record: `base` with the record's network weights."""
        if "network" not in doc:
            raise ValueError("this record holds the network's checksum, not its weights")
        x = jnp.asarray(np.asarray(doc["network"], np.float64))
        return self.gains(controller, base, x)
