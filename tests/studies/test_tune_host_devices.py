"""Tuning on several CPU host devices: what each search program may contain there.

XLA:CPU's LAPACK kernels split a batch over the thread pool the host devices execute on and
block until the pieces are done; with two devices on two cores both threads can block with
the pieces still queued, and the program never returns (a `tune` of LQR-PM on 16 validation
scenarios hung). The checks run in a child with two host devices: XLA reads its flags once.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

_ROOT = Path(__file__).parents[2]

_CHILD = """
import json, re
import jax, jax.numpy as jnp
jax.config.update("jax_enable_x64", True)
import jaxchair as jc
from jaxchair.studies import tune as tune_lib
from jaxchair.studies.tune._box import batch_devices
from jaxchair.studies.tune._objective import batch_validity, evaluate_fn

# The realism of the tuning that hung: limits, lag, noise, a ranged push, delay.
realism = {
    "tau_w_max": 150.0, "tau_p_max": 50.0, "motor_lag": 0.01, "noise_theta_b": 0.002,
    "noise_dtheta_b": 0.02, "push_force": (-300.0, 300.0), "push_start": 0.005,
    "push_duration": 0.002,
}
box = tune_lib.ScenarioBox(theta_b0=(-0.3, 0.3), omega_d=(0.0, 8.0), realism=realism)
config = jc.SimConfig(T=0.01, delay_periods=2)
found = {"devices": jax.local_device_count()}
for name, model_name in (("lqr_pm", "pendulum"), ("hsmc", "conventional")):
    model, controller = jc.get_model(model_name), jc.get_controller(name)
    draw = tune_lib.batch_sampler(model, box, 16, jc.TABLE_2, jnp.float64, batch_devices(controller))
    scenarios = draw(jax.random.PRNGKey(0))
    programs = {
        "evaluate": evaluate_fn(model, controller, tune_lib.TuneObjective(), config, False),
        "validity": batch_validity(controller, config),
    }
    for program, fn in programs.items():
        hlo = jax.jit(fn).lower(controller.default_gains, scenarios).compile().as_text()
        partitions = re.search(r"num_partitions=(\\d+)", hlo)
        found[f"{name}/{program}"] = {
            "batch_devices": len(scenarios.initial.q.sharding.device_set),
            "partitions": int(partitions.group(1)) if partitions else 1,
            "lapack": len(re.findall(r'custom_call_target="lapack_', hlo)),
            "collectives": len(re.findall(r"all-reduce\\(|all-gather\\(|collective-permute\\(|all-to-all\\(", hlo)),
        }
print(json.dumps(found))
"""


@pytest.fixture(scope="module")
def programs() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(_ROOT), env.get("PYTHONPATH", "")])
    env["XLA_FLAGS"] = "--xla_force_host_platform_device_count=2"
    # Only compiled, never run: a program that could deadlock cannot hang the suite.
    run = subprocess.run(
        [sys.executable, "-c", _CHILD], capture_output=True, text=True, timeout=600, env=env
    )
    assert run.returncode == 0, run.stderr
    found = json.loads(run.stdout.strip().splitlines()[-1])
    assert found.pop("devices") == 2
    return found


@pytest.mark.slow
def test_no_lapack_call_runs_split_over_host_devices(programs):
    """LQR's Riccati solve is LAPACK: its programs run on one device; HSMC's, with no LAPACK
    call, still split the batch over both."""
    assert programs["lqr_pm/evaluate"]["lapack"] > 0  # the hazard is there to be kept apart
    for name, program in programs.items():
        assert program["lapack"] == 0 or program["partitions"] == 1, name
    assert programs["lqr_pm/evaluate"]["batch_devices"] == 1
    assert programs["hsmc/evaluate"]["batch_devices"] == 2
    assert programs["hsmc/evaluate"]["partitions"] == 2


@pytest.mark.slow
def test_validation_programs_need_no_collective(programs):
    """One scenario's run needs nothing from another's, noise, delay and push included: a
    validation program split over the devices exchanges nothing between them (the batch
    numbers are reduced in NumPy)."""
    for name, program in programs.items():
        assert program["collectives"] == 0, name
