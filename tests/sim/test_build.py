"""The one scenario builder: every command compiles the same stages for the same options."""

from __future__ import annotations

import pytest

import jaxchair as jc
from jaxchair.cli import attach_negative_values, build_parser
from jaxchair.cli import simulate as simulate_cli
from jaxchair.cli.sweep import build_sweep_spec
from jaxchair.sim import Realism, SimConfig, Stages, build_run, stages_of
from jaxchair.studies import runner
from jaxchair.studies.engine import INDEX, lane_run

# Realism flags, as both commands take them, and the stages they must compile in.
OPTIONS = [
    ([], ()),
    (["--motor-lag", "0"], ()),  # an "off" value: no stage, in sweep as in simulate
    (["--noise", "theta_b=0"], ()),
    (["--push-force", "0"], ()),
    (["--motor-lag", "0.01"], ("saturation", "lag")),
    (["--tau-w-max", "150", "--motor-lag", "0"], ("saturation", "lag")),
    (["--noise", "theta_b=0.001", "--delay-periods", "1"], ("noise", "delay")),
    (["--push-force", "50", "--push-start", "0.1", "--push-duration", "0.2"], ("push",)),
]


def _simulate_stages(flags: list[str]) -> Stages:
    """The stages `jaxchair simulate` compiles for `flags` (its own path to the scenario)."""
    argv = ["simulate", "--T", "0.1", *flags]
    args = build_parser().parse_args(attach_negative_values(_pulse_flags(argv)))
    call = simulate_cli._prepare(args).call
    _, scenario, _ = runner._prepared(
        call["model"],
        call["controller"],
        {k: call[k] for k in ("theta_b0", "omega_d", "delta_m_b")},
        call["gains"],
        {"nominal": call["nominal"]},
        call["config"],
        call["realism"],
        call["dtype"],
        call["record"],
    )
    return Stages.of_scenario(scenario, call["config"])


def _pulse_flags(argv: list[str]) -> list[str]:
    """`simulate` takes one push as `--push F:S:D`; `sweep` as three flags."""
    names = ("--push-force", "--push-start", "--push-duration")
    if not any(a in names for a in argv):
        return argv
    values = {a: argv[i + 1] for i, a in enumerate(argv) if a in names}
    rest = [a for i, a in enumerate(argv) if a not in names and argv[i - 1] not in names]
    return [*rest, "--push", ":".join(values.get(n, "0") for n in names)]


def _sweep_stages(flags: list[str]) -> Stages:
    """The stages the sweep engine compiles for `flags`, from a lane's scenario."""
    argv = ["sweep", "--controllers", "qsmc", "--theta-b0", "0:0.1:2", "--T", "0.1", *flags]
    spec = build_sweep_spec(build_parser().parse_args(attach_negative_values(argv)))
    _, _, scenario_of = lane_run(spec, "qsmc")
    point = {"theta_b0": 0.1, INDEX: 0}
    scenario, _ = scenario_of(point)
    return Stages.of_scenario(scenario, spec.config)


@pytest.mark.parametrize(("flags", "names"), OPTIONS, ids=lambda v: " ".join(v) or "paper")
def test_simulate_and_sweep_compile_the_same_stages(flags, names):
    ours, theirs = _simulate_stages(flags), _sweep_stages(flags)
    assert ours == theirs
    assert ours.names == names


def test_stages_of_is_the_rule_of_realism_and_varied_names():
    config = SimConfig(T=0.1)
    assert stages_of(Realism(), config) == Stages()
    assert stages_of(Realism(motor_lag=0.0), config) == Stages()
    assert stages_of(Realism(), config, ["motor_lag"]).names == ("saturation", "lag")
    assert stages_of(Realism(), config, ["push_force"]).push
    assert stages_of(Realism(), config, ["push_start"]) == Stages()  # no force, no push
    assert stages_of(Realism(noise_theta_w=0.01), config).noise
    assert stages_of(Realism(), SimConfig(T=0.1, delay_periods=2)).names == ("delay",)


def test_build_run_takes_inputs_over_realism_and_refuses_unknown_names():
    model, controller = jc.physics.pendulum(), jc.control.qsmc()
    realism = Realism(tau_w_max=100.0, noise_seed=3, plant_deltas={"b_w": 0.1})
    built = build_run(model, controller, {"tau_w_max": 50.0, "l": 0.35, "c1": 2.0}, realism)
    assert float(built.scenario.actuators.tau_w_max) == 50.0
    assert float(built.scenario.plant.l) == 0.35
    assert float(built.scenario.plant.b_w) == pytest.approx(0.1)
    assert float(built.gains.c1) == 2.0
    assert built.stages == Stages.of_scenario(built.scenario, SimConfig())
    with pytest.raises(ValueError, match="unknown input"):
        build_run(model, controller, {"theta_b": 0.1})
