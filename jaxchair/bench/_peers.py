"""The peers `jaxchair bench` races the engine against, where they are installed: numba (a
hand-written parallel kernel, `_numba`) and diffrax (the JAX ODE library, `_diffrax`).

Each is found by importing it (a broken install counts as missing), and each gives the bench
one thing: `runner(theta_b0, delta_m_b, omega_d, controller=, config=) -> (run, workers)`,
its inputs prepared once, `run(n_steps)` returning the metrics after `n_steps` steps (so a
timed repeat holds no set-up and one compile serves every horizon) and `workers` the
threads or devices it runs on. Both run in float64 only.
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Callable
from typing import Any

SKIP_NOTE = "pip install jaxchair[bench]"
"""Why a missing peer's row and columns say "skipped"."""

Runner = Callable[..., tuple[Callable[[int], dict[str, Any]], int]]


@dataclasses.dataclass(frozen=True)
class Peer:
    """A peer implementation of the rollout.

    Arguments:
    - `name`: its row's `impl`, and the package it needs.
    - `runner`: the dotted path of its runner function (imported only when it runs).
    - `describe`: how it computes, for the row's note.
    """

    name: str
    runner: str
    describe: str

    def version(self) -> str | None:
        """The package's version, or None where it cannot be imported."""
        try:
            module = importlib.import_module(self.name)
        except ImportError:
            return None
        return getattr(module, "__version__", "unknown")

    def load_runner(self) -> Runner:
        """The runner function (importing its module, and so the package)."""
        module, name = self.runner.rsplit(".", 1)
        return getattr(importlib.import_module(module), name)


PEERS: dict[str, Peer] = {
    "numba": Peer(
        "numba",
        "jaxchair.bench._numba.numba_runner",
        "hand-written scalar kernel, prange over scenarios on all numba threads",
    ),
    "diffrax": Peer(
        "diffrax",
        "jaxchair.bench._diffrax.diffrax_runner",
        "vmapped diffeqsolve per step, classical RK4 from a Butcher tableau, constant step",
    ),
}


def peer_versions() -> dict[str, str | None]:
    """Each peer's version (None: not installed), for bench.json's `machine`."""
    return {name: peer.version() for name, peer in PEERS.items()}
