"""Shared test setup: float64 everywhere (SPEC: "float64 for reproduction")."""

import jax

jax.config.update("jax_enable_x64", True)
