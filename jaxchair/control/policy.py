"""Trainable policies: a small neural network acting as a bounded residual on a linear law.

Not in the paper: the trainable controller of issue 25, on both chairs (`policy_cm`,
`policy_pm`). Each control instant

    u = u_base(x) + s ⊙ tanh(N(φ / φ_s)),

where `u_base` is the base controller's law (`POLICY_BASES`: the LQI of the same chair,
`jaxchair.control.lqi`), `N` a tanh MLP (`PolicyNetwork`, equinox), `s` the residual's
bound per input (`RESIDUAL_SCALE`, N·m) and φ the features (`FEATURES`, divided by the fixed
scales `FEATURE_SCALE` so that each is of order one):

    φ = [θ_b, θ̇_b, θ̇_w − ω_d, (θ_p, θ̇_p,) ω_d, z],   z = ∫ (θ̇_w − ω_d) dt,

all as measured (Eq. 5's e1, e2, e4; the pendulum's angle and rate; the reference speed;
the integral of the speed error). z is the base LQI's own integrator, its controller state
(`LQIState`, integrated at the control instants); the policy's state is the base's, so the
network adds parameters and no memory. The network's last layer starts at zero, so a fresh
policy *is* its base law, torque for torque. The torques go through the actuator path (limits, lag) like any
controller's.

The gains (`PolicyConventionalGains`, `PolicyPendulumGains`) are the base's gains (its
fields, by name: `--gain q_theta_b=...` works) plus `network`. A policy is stored as a
policy file (`jaxchair.io.save_gains`; format in docs/controllers.md, "Policies").
"""

from __future__ import annotations

import dataclasses
import functools
import re
from collections.abc import Mapping
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from jaxchair._pytree import is_concrete, pytree_dataclass
from jaxchair.control._base import Controller, get_controller, register_controller, tracking_errors
from jaxchair.control.lqi import LQIConventionalGains, LQIPendulumGains
from jaxchair.physics import ChairState, PhysicalParams, Reference, desired_at

FEATURES: dict[str, tuple[str, ...]] = {
    "conventional": ("theta_b", "dtheta_b", "dtheta_w_error", "omega_d", "z"),
    "pendulum": (
        "theta_b",
        "dtheta_b",
        "dtheta_w_error",
        "theta_p",
        "dtheta_p",
        "omega_d",
        "z",
    ),
}
"""The network's inputs by model, in order (see the module's docstring)."""
FEATURE_SCALE: dict[str, float] = {
    "theta_b": 0.1,
    "dtheta_b": 0.5,
    "dtheta_w_error": 2.0,
    "theta_p": 0.5,
    "dtheta_p": 2.0,
    "omega_d": 8.0,
    "z": 1.0,
}
"""What each feature is divided by (rad, rad/s): a typical excursion in the issue-25 box,
so that the network sees inputs of order one."""
RESIDUAL_SCALE: dict[str, tuple[float, ...]] = {
    "conventional": (100.0,),
    "pendulum": (100.0, 30.0),
}
"""The bound s of the residual torque per input (N·m): [τ_w] or [τ_w, τ_p]. Two thirds of
the issue-25 limits (150, 50 N·m), which the actuator path still applies to the sum."""
POLICY_BASES: dict[str, str] = {"conventional": "lqi_cm", "pendulum": "lqi_pm"}
"""The base law each chair's policy adds its residual to: the LQI, whose integral z the
network also reads."""
DEFAULT_HIDDEN = (32, 32)
"""Hidden widths of the default network (`gains_type()`)."""
DEFAULT_SEED = 0
"""`numpy.random.default_rng(DEFAULT_SEED)` draws the default network (`gains_type()`)."""
ACTIVATION = "tanh"
"""The hidden layers' activation (the only one of file format version 1)."""

_LAYER_KEY = re.compile(r"layers\.(0|[1-9][0-9]*)\.(weight|bias)\Z")


def _network_module() -> Any:
    # equinox is imported where a network is first built, not by `import jaxchair`.
    from jaxchair.control import _network

    return _network


def network_sizes(model: str, hidden: tuple[int, ...]) -> tuple[int, ...]:
    """(inputs, hidden..., outputs) of `model`'s policy network with these hidden widths."""
    return (len(FEATURES[model]), *hidden, len(RESIDUAL_SCALE[model]))


def network_arrays(network: Any) -> dict[str, Any]:
    """The network's arrays by name, `layers.I.weight` (out, in) and `layers.I.bias` (out,),
    input layer first: the `params` table of a policy file (values as held, not copied)."""
    out: dict[str, Any] = {}
    for i, layer in enumerate(network.layers):
        out[f"layers.{i}.weight"] = layer.weight
        out[f"layers.{i}.bias"] = layer.bias
    return out


def hidden_sizes(network: Any) -> tuple[int, ...]:
    """The hidden widths of a policy network (its layers' output sizes but the last)."""
    return tuple(int(np.shape(layer.weight)[0]) for layer in network.layers[:-1])


def as_network(value: Any, model: str, where: str) -> Any:
    """A `PolicyNetwork` for `model` from a network or a table of its arrays, checked.

    Arguments:
    - `value`: a `PolicyNetwork`, or `{name: array}` as `network_arrays` gives (nested
      lists are taken as float64, arrays keep their dtype).
    - `model`: `"conventional"` or `"pendulum"` (the input and output sizes).
    - `where`: the owner, for messages.

    Refused (`ValueError` naming the array): unknown or missing names, shapes that do not
    chain from the features to the inputs, arrays that are not real floats, concrete values
    that are not finite. Traced values are checked by shape only.
    """
    net_mod = _network_module()
    if isinstance(value, net_mod.PolicyNetwork):
        pairs = [(layer.weight, layer.bias) for layer in value.layers]
    elif isinstance(value, Mapping):
        pairs = _pairs_from_table(value, where)
    else:
        raise ValueError(
            f"{where}: expected a policy network or a table of its arrays "
            f"(layers.I.weight, layers.I.bias), got {type(value).__name__}"
        )
    n_in, n_out = len(FEATURES[model]), len(RESIDUAL_SCALE[model])
    expected_in = n_in
    for i, (weight, bias) in enumerate(pairs):
        for name, array, ndim in (("weight", weight, 2), ("bias", bias, 1)):
            label = f"{where}: layers.{i}.{name}"
            dtype = getattr(array, "dtype", None)
            if dtype is None or not jnp.issubdtype(dtype, jnp.floating):
                raise ValueError(f"{label}: must be an array of real floats, got {dtype}")
            if np.ndim(array) != ndim:
                raise ValueError(f"{label}: must be {ndim}-D, got shape {np.shape(array)}")
            if is_concrete(array) and not np.all(np.isfinite(np.asarray(array))):
                raise ValueError(f"{label}: must be finite (holds NaN or inf)")
        rows, cols = np.shape(weight)
        if cols != expected_in:
            raise ValueError(
                f"{where}: layers.{i}.weight has {cols} columns, expected {expected_in} "
                f"({'the features' if i == 0 else f'layers.{i - 1} outputs'})"
            )
        if np.shape(bias) != (rows,):
            raise ValueError(
                f"{where}: layers.{i}.bias has shape {np.shape(bias)}, expected ({rows},)"
            )
        expected_in = rows
    if expected_in != n_out:
        raise ValueError(
            f"{where}: the last layer has {expected_in} outputs, expected {n_out} (the "
            f"{model} chair's torques)"
        )
    if isinstance(value, net_mod.PolicyNetwork):
        return value
    return net_mod.from_layers(pairs)


def _pairs_from_table(table: Mapping, where: str) -> list[tuple[Any, Any]]:
    found: dict[int, dict[str, Any]] = {}
    for key, array in table.items():
        m = _LAYER_KEY.match(key) if isinstance(key, str) else None
        if m is None:
            raise ValueError(
                f"{where}: unknown array {key!r} (expected layers.I.weight, layers.I.bias)"
            )
        if not hasattr(array, "dtype"):
            array = _float_array(f"{where}: {key}", array)
        found.setdefault(int(m.group(1)), {})[m.group(2)] = array
    if not found:
        raise ValueError(f"{where}: no arrays (expected layers.0.weight, layers.0.bias, ...)")
    pairs = []
    for i in range(max(found) + 1):
        for name in ("weight", "bias"):
            if name not in found.get(i, {}):
                raise ValueError(f"{where}: layers.{i}.{name} is missing")
        pairs.append((found[i]["weight"], found[i]["bias"]))
    return pairs


def _float_array(where: str, value: Any) -> np.ndarray:
    """Nested lists of real numbers (not booleans) as a float64 array; else `ValueError`."""

    def check(v: Any) -> None:
        if isinstance(v, (list, tuple)):
            for item in v:
                check(item)
        elif isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
            raise ValueError(f"{where}: must hold numbers only, got {type(v).__name__}")

    check(value)
    try:
        return np.array(value, dtype=np.float64)
    except (ValueError, OverflowError):  # ragged lists
        raise ValueError(f"{where}: not a rectangular array of numbers") from None


@functools.lru_cache(maxsize=8)
def default_network(model: str) -> Any:
    """`model`'s default network: hidden widths `DEFAULT_HIDDEN`, drawn by
    `numpy.random.default_rng(DEFAULT_SEED)` as `init_policy` draws (uniform ±1/√fan_in,
    in float32), held as read-only float64 NumPy arrays, last layer zero. NumPy, not a JAX
    key: every `gains_type()` holds it, and eager JAX draws cost seconds to compile."""
    net_mod = _network_module()
    network = net_mod.seeded_network(DEFAULT_SEED, network_sizes(model, DEFAULT_HIDDEN), np.float64)
    for array in jax.tree_util.tree_leaves(network):
        array.flags.writeable = False
    return network


class _PolicyGainsMixin:
    MODEL = ""

    def _check_network(self) -> None:
        where = f"{type(self).__name__}.network"
        object.__setattr__(self, "network", as_network(self.network, self.MODEL, where))


@pytree_dataclass
class PolicyConventionalGains(LQIConventionalGains, _PolicyGainsMixin):
    """A conventional-chair policy: the base LQI's weights (`LQIConventionalGains`'s fields
    and defaults) plus the residual network.

    `PolicyConventionalGains()` is the default: the base's gains and `default_network`
    (a fresh policy: its torques are the base's). `init_policy` draws another.

    Arguments:
    - the base's weights, as `LQIConventionalGains`.
    - `network`: a `PolicyNetwork`, or a table of its arrays (`network_arrays`).
    """

    network: Any = dataclasses.field(default_factory=lambda: default_network("conventional"))
    MODEL = "conventional"

    def __post_init__(self) -> None:
        super().__post_init__()
        self._check_network()


@pytree_dataclass
class PolicyPendulumGains(LQIPendulumGains, _PolicyGainsMixin):
    """A pendulum-chair policy: the base LQI's weights (`LQIPendulumGains`'s fields and
    defaults) plus the residual network.

    `PolicyPendulumGains()` is the default: the base's gains and `default_network` (a fresh
    policy: its torques are the base's). `init_policy` draws another.

    Arguments:
    - the base's weights, as `LQIPendulumGains`.
    - `network`: a `PolicyNetwork`, or a table of its arrays (`network_arrays`).
    """

    network: Any = dataclasses.field(default_factory=lambda: default_network("pendulum"))
    MODEL = "pendulum"

    def __post_init__(self) -> None:
        super().__post_init__()
        self._check_network()


POLICY_GAINS: dict[str, type] = {
    "conventional": PolicyConventionalGains,
    "pendulum": PolicyPendulumGains,
}
"""Each chair's policy gains class."""


def is_policy(obj: Any) -> bool:
    """Whether `obj` (a `Controller`, or gains) is a policy (its gains hold a network)."""
    if isinstance(obj, Controller):
        return isinstance(obj.gains_type, type) and issubclass(obj.gains_type, _PolicyGainsMixin)
    return isinstance(obj, _PolicyGainsMixin)


def base_gains(gains: Any, base: Controller) -> Any:
    """The base controller's gains out of a policy's (its fields, by name), without
    re-validating them: traced values pass (the policy's constructor checked concrete ones)."""
    names = base.gain_names
    treedef = jax.tree_util.tree_structure(base.default_gains)
    return jax.tree_util.tree_unflatten(treedef, [getattr(gains, n) for n in names])


def with_network(gains: Any, network: Any) -> Any:
    """`gains` with another network (checked as the constructor checks it)."""
    return dataclasses.replace(gains, network=network)


def init_policy(
    key: Array,
    controller: Controller,
    hidden: tuple[int, ...] = DEFAULT_HIDDEN,
    gains: Any = None,
    dtype: Any = None,
) -> Any:
    """A fresh policy's gains: a network drawn from `key`, its last layer zero.

    Arguments:
    - `key`: a JAX PRNG key (`jax.random.key(seed)`); the draw is the same with and
      without x64.
    - `controller`: `policy_cm()` or `policy_pm()` (or any policy controller).
    - `hidden`: the hidden layers' widths (any number, any widths ≥ 1).
    - `gains`: the policy gains whose base weights to keep (default the base's defaults).
    - `dtype`: the network's float dtype; default JAX's default float.
    """
    if not is_policy(controller):
        raise ValueError(f"init_policy: controller {controller.name!r} is not a policy")
    hidden = tuple(hidden)
    if not all(
        isinstance(h, (int, np.integer)) and not isinstance(h, bool) and h >= 1 for h in hidden
    ):
        raise ValueError(f"init_policy: hidden widths must be integers >= 1, got {hidden!r}")
    dtype = jax.dtypes.canonicalize_dtype(jnp.float64) if dtype is None else np.dtype(dtype)
    model = controller.gains_type.MODEL
    network = _network_module().init_network(key, network_sizes(model, hidden), dtype)
    gains = controller.default_gains if gains is None else gains
    return with_network(gains, network)


@pytree_dataclass
class PolicyControlGains:
    """What a policy's `prepare` makes of its gains: the base's prepared gains and the
    network.

    Arguments:
    - `base`: the base controller's `prepare` output (or its gains where it has none).
    - `network`: the residual network.
    """

    base: Any
    network: Any


def policy_features(
    state: ChairState, t: Array, reference: Reference, z: Array, model: str
) -> Array:
    """φ / φ_s: the network's input (`FEATURES`, scaled by `FEATURE_SCALE`).

    Arguments:
    - `state`: the measured state.
    - `t`: time (s).
    - `reference`: the desired motion.
    - `z`: the speed error's integral (rad).
    - `model`: `"conventional"` or `"pendulum"`.
    """
    e1, e2, _, e4 = tracking_errors(state, desired_at(reference, t))
    values = {
        "theta_b": e1,
        "dtheta_b": e2,
        "dtheta_w_error": e4,
        "omega_d": jnp.asarray(reference.omega_d, e4.dtype),
        "z": z,
    }
    if model == "pendulum":
        values.update(theta_p=state.q[2], dtheta_p=state.dq[2])
    names = FEATURES[model]
    scale = np.array([FEATURE_SCALE[n] for n in names])
    return jnp.stack([values[n] for n in names]) / scale.astype(e4.dtype)


def policy_options(controller: Controller) -> dict[str, Any]:
    """The architecture a policy file records and checks: base law, features and their
    scales, residual bounds, activation (the hidden widths are the file's arrays')."""
    model = controller.gains_type.MODEL
    return {
        "base": POLICY_BASES[model],
        "features": list(FEATURES[model]),
        "feature_scale": [FEATURE_SCALE[n] for n in FEATURES[model]],
        "residual_scale": list(RESIDUAL_SCALE[model]),
        "activation": ACTIVATION,
    }


def _make_policy(name: str, model: str, motor_reaction: bool) -> Controller:
    base = get_controller(POLICY_BASES[model], motor_reaction=motor_reaction)
    residual_names = ("residual_w", "residual_p")[: len(RESIDUAL_SCALE[model])]
    scale = np.array(RESIDUAL_SCALE[model])

    def prepare(nominal: PhysicalParams, reference: Reference, gains: Any) -> PolicyControlGains:
        return PolicyControlGains(
            base=base.prepare(nominal, reference, base_gains(gains, base)), network=gains.network
        )

    def init_state(
        measured: ChairState, nominal: PhysicalParams, reference: Reference, cg: Any
    ) -> Any:
        return base.init_state(measured, nominal, reference, cg.base)

    def control(
        state: ChairState,
        t: Array,
        reference: Reference,
        nominal: PhysicalParams,
        cg: PolicyControlGains,
        memory: Any,
    ) -> tuple[Array, dict, Any]:
        torques, diagnostics, memory = base.control(state, t, reference, nominal, cg.base, memory)
        # The base's z after this instant's increment: the integral the LQI law just used.
        phi = policy_features(state, t, reference, memory.speed_integral, model)
        residual = scale.astype(torques.dtype) * jnp.tanh(cg.network(phi.astype(torques.dtype)))
        diagnostics = {**diagnostics, **dict(zip(residual_names, residual, strict=True))}
        return torques + residual, diagnostics, memory

    return Controller(
        name=name,
        model=model,
        gains_type=POLICY_GAINS[model],
        control=control,
        diagnostic_names=(*base.diagnostic_names, *residual_names),
        options={"motor_reaction": motor_reaction, "base": base.name},
        prepare=prepare,
        init_state=init_state,
    )


@register_controller("policy_cm", model="conventional")
def policy_cm(motor_reaction: bool = False) -> Controller:
    """The conventional chair's trainable policy: `POLICY_BASES` law plus a network residual.

    Arguments:
    - `motor_reaction`: passed to the base law (whether the model it believes includes the
      wheel motor's reaction on the body).
    """
    return _make_policy("policy_cm", "conventional", motor_reaction)


@register_controller("policy_pm", model="pendulum")
def policy_pm(motor_reaction: bool = False) -> Controller:
    """The pendulum chair's trainable policy: `POLICY_BASES` law plus a network residual.

    Arguments:
    - `motor_reaction`: passed to the base law (whether the model it believes includes the
      wheel motor's reaction on the body).
    """
    return _make_policy("policy_pm", "pendulum", motor_reaction)
