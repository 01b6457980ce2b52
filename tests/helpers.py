"""Shared helpers for the test suite (not a test module)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as np

import jaxchair as jc
from jaxchair._pytree import as_dict
from jaxchair.io import _atomic

# The paper's pairings: (model name, controller name).
PAIRS = [("conventional", "hsmc"), ("pendulum", "qsmc")]


def random_params(
    rng: np.random.Generator, n: int | None = None, world: bool = False
) -> jc.PhysicalParams:
    """Random physical parameters: positive masses/inertias/lengths, nonzero b and J_b;
    with `world`, also a slope and a rider's lean (SPEC, "Beyond the paper") of up to
    ±1.2 rad (flat otherwise: a lean moves the upright equilibrium the controllers assume).

    With `n`, every field is a 1-D batch of length `n` (for `jax.vmap`). No friction
    (`b_w = b_p = 0`, batched too): the paper's M, H, G are what these tests compare.
    """
    shape = () if n is None else (n,)

    def u(lo: float, hi: float) -> jnp.ndarray:
        return jnp.asarray(rng.uniform(lo, hi, size=shape), dtype=jnp.float64)

    return jc.PhysicalParams(
        m_w=u(1.0, 30.0),
        m_b=u(10.0, 120.0),
        m_p=u(1.0, 40.0),
        J_w=u(0.05, 2.0),
        J_b=u(0.05, 5.0),
        J_p=u(0.01, 1.0),
        r=u(0.1, 0.5),
        l=u(0.05, 0.8),
        l_p=u(0.05, 0.5),
        b=u(0.05, 0.5),
        g=u(1.0, 20.0),
        b_w=jnp.zeros(shape, dtype=jnp.float64),
        b_p=jnp.zeros(shape, dtype=jnp.float64),
        slope=u(-1.2, 1.2) if world else jnp.zeros(shape, dtype=jnp.float64),
        lean=u(-1.2, 1.2) if world else jnp.zeros(shape, dtype=jnp.float64),
    )


def random_states(rng: np.random.Generator, n_dof: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """`n` random (q, q̇): angles anywhere on the circle, rates of a few rad/s."""
    q = rng.uniform(-np.pi, np.pi, size=(n, n_dof))
    dq = rng.normal(0.0, 3.0, size=(n, n_dof))
    return q, dq


def metrics_dict(metrics: jc.Metrics) -> dict[str, np.ndarray]:
    """Metrics as a dict of numpy arrays (batched or not)."""
    return {k: np.asarray(v) for k, v in as_dict(metrics).items()}


def assert_metrics_close(a: jc.Metrics, b: jc.Metrics, rtol: float, atol: float = 0.0) -> None:
    """Every metric equal (booleans) or close (floats, NaN == NaN)."""
    da, db = metrics_dict(a), metrics_dict(b)
    assert da.keys() == db.keys()
    for name in da:
        x, y = da[name], db[name]
        assert x.shape == y.shape, name
        if x.dtype == np.bool_:
            np.testing.assert_array_equal(x, y, err_msg=name)
        else:
            np.testing.assert_allclose(x, y, rtol=rtol, atol=atol, equal_nan=True, err_msg=name)


HOLD_LOCK = """
import os, sys, time, types
# The packages without their __init__ (which import JAX): _atomic needs only _validate.
io_dir = os.path.dirname(sys.argv[1])
for name, path in (("jaxchair", os.path.dirname(io_dir)), ("jaxchair.io", io_dir)):
    sys.modules[name] = types.ModuleType(name)
    sys.modules[name].__path__ = [path]
import jaxchair.io._atomic as atomic
atomic.FolderLock(sys.argv[2], "test holder").acquire()
print("locked", flush=True)
time.sleep(600)
"""


def hold_lock(folder: Path) -> subprocess.Popen:
    """A child process holding `folder`'s lock, once it says so (it imports only
    `jaxchair.io._atomic`: fast). The caller kills it."""
    store_file = Path(_atomic.__file__)
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(store_file.parents[2]), env.get("PYTHONPATH", "")])
    env["JAX_PLATFORMS"] = "cpu"
    env.pop("XLA_FLAGS", None)
    child = subprocess.Popen(
        [sys.executable, "-c", HOLD_LOCK, str(store_file), str(folder)],
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    assert child.stdout is not None and child.stdout.readline().strip() == "locked"
    return child
