"""`jaxchair bench`: the sweep engine's throughput against NumPy, numba, diffrax and scipy.

Nothing else in jaxchair imports this package.
"""

from jaxchair.bench._run import format_table, run_bench

__all__ = ["format_table", "run_bench"]
