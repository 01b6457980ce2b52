"""Controllers: every module in this package registers one (see `_base.py`)."""

import importlib
import pkgutil

from ._base import (
    CONTROLLERS,
    DEFAULT_MODEL,
    Controller,
    get_controller,
    register_controller,
    smooth_sign,
    tracking_errors,
)

for _info in pkgutil.iter_modules(__path__):
    if not _info.name.startswith("_"):
        importlib.import_module(f"{__name__}.{_info.name}")

from .hsmc import HSMCGains, hsmc  # noqa: E402
from .lqr import LQRConventionalGains, LQRPendulumGains, lqr_cm, lqr_pm  # noqa: E402
from .qsmc import QSMCGains, qsmc  # noqa: E402

__all__ = [
    "CONTROLLERS",
    "DEFAULT_MODEL",
    "Controller",
    "HSMCGains",
    "LQRConventionalGains",
    "LQRPendulumGains",
    "QSMCGains",
    "get_controller",
    "hsmc",
    "lqr_cm",
    "lqr_pm",
    "qsmc",
    "register_controller",
    "smooth_sign",
    "tracking_errors",
]
