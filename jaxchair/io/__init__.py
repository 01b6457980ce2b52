"""Files in and out: gains (JSON), trajectories (NPZ or CF NetCDF), durable result folders.

Nothing here loads a pickle: results are NetCDF, NPZ (`allow_pickle=False`) or JSON.
"""

from jaxchair.io._files import (
    gains_to_dict,
    load_gains,
    load_trajectory_npz,
    save_gains,
    save_trajectory,
    trajectory_dataset,
)

__all__ = [
    "gains_to_dict",
    "load_gains",
    "load_trajectory_npz",
    "save_gains",
    "save_trajectory",
    "trajectory_dataset",
]
