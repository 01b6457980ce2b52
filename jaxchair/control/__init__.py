"""Controllers: HSMC (Section 4.1), QSMC (Section 4.2), the LQR baselines, LQI and the
trainable policies.

Each module registers its controller by name (`register_controller`); importing this
package imports all of them.
"""

from jaxchair.control._base import (
    CONTROLLERS,
    DEFAULT_MODEL,
    Controller,
    get_controller,
    register_controller,
    smooth_sign,
    tracking_errors,
)
from jaxchair.control.hsmc import HSMCGains, hsmc
from jaxchair.control.lqi import LQIConventionalGains, LQIPendulumGains, LQIState, lqi_cm, lqi_pm
from jaxchair.control.lqr import LQRConventionalGains, LQRPendulumGains, lqr_cm, lqr_pm
from jaxchair.control.policy import (
    PolicyConventionalGains,
    PolicyPendulumGains,
    init_policy,
    is_policy,
    network_arrays,
    policy_cm,
    policy_options,
    policy_pm,
)
from jaxchair.control.qsmc import QSMCGains, qsmc

__all__ = [
    "CONTROLLERS",
    "DEFAULT_MODEL",
    "Controller",
    "HSMCGains",
    "LQIConventionalGains",
    "LQIPendulumGains",
    "LQIState",
    "LQRConventionalGains",
    "LQRPendulumGains",
    "PolicyConventionalGains",
    "PolicyPendulumGains",
    "QSMCGains",
    "get_controller",
    "hsmc",
    "init_policy",
    "is_policy",
    "lqi_cm",
    "lqi_pm",
    "lqr_cm",
    "lqr_pm",
    "network_arrays",
    "policy_cm",
    "policy_options",
    "policy_pm",
    "qsmc",
    "register_controller",
    "smooth_sign",
    "tracking_errors",
]
