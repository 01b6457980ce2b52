"""`tune --resume` and the tracking target: an interrupted search goes on from its
checkpoint to the uninterrupted result, bit for bit; a resume with other arguments is
refused naming the field; `--verdict tracking` costs and selects by SPEC's tracking."""

from __future__ import annotations

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import jaxchair as jc
from jaxchair import cli as cli_module
from jaxchair.cli import main
from jaxchair.io._files import write_json
from jaxchair.runtime import enable_compilation_cache
from jaxchair.sim._metrics import TRACKING_ABS, TRACKING_REL
from jaxchair.studies import tune as tune_lib
from jaxchair.studies.tune import job_difference
from jaxchair.studies.tune._folder import _load_checkpoint, _read_checkpoint, _Run, _save_checkpoint
from tests.studies.test_sweep import cli, kill_when

BOX = tune_lib.ScenarioBox(theta_b0=(0.05, 0.3), delta_m_b=(-10.0, 10.0), omega_d=10.0)
TINY = [
    "tune", "--controller", "qsmc", "--T", "0.05", "--steps", "12", "--batch", "4",
    "--validation", "4", "--eval-every", "2", "--baseline", "none", "--heldout", "2x2",
    "--verdict", "tracking", "--quiet", "--host-devices", "1",
]  # fmt: skip
"""A tiny job: the gradient search (CMA-ES's resume is tested through the API, cheaper), its
held-out sweeps and report."""


def _strip(history: list[dict]) -> list[dict]:
    """A history without its wall times, the one thing a resumed run cannot repeat."""
    return [{k: v for k, v in r.items() if k != "seconds"} for r in history]


# -- the folder's rules, before any compute ---------------------------------------------

leaves = st.one_of(st.integers(-5, 5), st.floats(-2, 2), st.booleans(), st.text(max_size=3))
documents = st.recursive(
    leaves, lambda inner: st.dictionaries(st.sampled_from("abcd"), inner, max_size=3), max_leaves=8
)


def _paths(doc, prefix=""):
    if isinstance(doc, dict):
        for key, value in doc.items():
            yield from _paths(value, f"{prefix}.{key}" if prefix else key)
    elif prefix:
        yield prefix


@given(documents.filter(lambda d: isinstance(d, dict)), st.data())
def test_job_difference_names_the_changed_field(doc, data):
    assert job_difference(doc, json.loads(json.dumps(doc))) is None
    paths = list(_paths(doc))
    if not paths:
        return
    path = data.draw(st.sampled_from(paths))
    changed = json.loads(json.dumps(doc))
    node = changed
    *parents, last = path.split(".")
    for key in parents:
        node = node[key]
    node[last] = [node[last]]  # a list where there was a leaf: always different
    found = job_difference(doc, changed)
    assert found is not None and found.startswith(f"{path} (stored ")
    del node[last]
    assert job_difference(doc, changed) == f"{path} (absent from this job)"


@pytest.fixture
def no_compute(monkeypatch):
    """Fail the test, instead of tuning, if a refused command line reaches its compute."""

    def refuse(*_args, **_kwargs):
        raise AssertionError("the command reached its compute stage")

    monkeypatch.setattr(cli_module._app, "computing", refuse)


def test_resume_is_refused_for_other_arguments_or_nothing(tmp_path, capsys, no_compute):
    from jaxchair.cli.tune import build_tune_job

    out = tmp_path / "run"

    def refused(*extra: str) -> str:
        assert main([*TINY, "--out", str(out), *extra]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("jaxchair: error:") and "\n" not in err
        return err

    assert "nothing to resume" in refused("--resume")
    assert "exclude each other" in refused("--resume", "--overwrite")
    out.mkdir()
    assert "nothing to resume" in refused("--resume")
    args = cli_module.build_parser().parse_args([*TINY[:], "--out", str(out)])
    write_json(out / "job.json", build_tune_job(args).to_dict())
    assert "pass --resume to finish it" in refused()
    err = refused("--resume", "--steps", "7")
    assert "settings.steps (stored 12, now 7)" in err
    assert "objective.verdict" in refused("--resume", "--verdict", "balanced")
    assert "objective.w_energy" in refused("--resume", "--weight", "w_energy=0.5")


def test_a_folder_whose_realism_names_ideal_values_still_resumes(tmp_path, capsys, no_compute):
    """A job.json whose box realism gives an option at its ideal value (`--motor-lag 0`:
    no lag) or a range as a list reads as this version's table: --resume accepts it, and
    the checkpoints keep the stored document's fingerprint."""
    from jaxchair.cli.tune import build_tune_job
    from jaxchair.io import fingerprint

    out = tmp_path / "run"
    out.mkdir()
    extra = ["--motor-lag", "0", "--push-force", "0:50", "--push-start", "0.02"]
    extra += ["--push-duration", "0.02"]
    args = cli_module.build_parser().parse_args([*TINY, *extra, "--out", str(out)])
    job = build_tune_job(args)
    doc = job.to_dict()
    assert doc["box"]["realism"] == {
        "push_start": 0.02,
        "push_duration": 0.02,
        "push_force": [0.0, 50.0],
    }
    assert job.box.realism.push_force == 25.0 and not job.box.has_actuators
    stored = json.loads(json.dumps(doc))
    stored["box"]["realism"] = {"motor_lag": 0.0, **stored["box"]["realism"]}
    write_json(out / "job.json", stored)
    assert tune_lib.canonical_job(stored) == doc
    tune_lib.check_out_folder(out, job, overwrite=False, resume=True)  # no refusal
    assert tune_lib.job_fingerprint(out, job, resume=True) == fingerprint(stored)
    assert tune_lib.job_fingerprint(out, job, resume=False) == fingerprint(doc)
    stored["box"]["realism"]["motor_lag"] = 0.01  # a real difference is still named
    write_json(out / "job.json", stored)
    assert main([*TINY, *extra, "--out", str(out), "--resume"]) == 2
    assert "box.realism.motor_lag (absent from this job)" in capsys.readouterr().err


def test_the_durable_layer_holds_a_tuning_folder_with_job_json_as_its_run_file(tmp_path):
    """`open_run` with tune's rules: a fresh run writes `job.json` (the job as it is, no
    format marker) and keeps the job; a resumed one keeps the stored document, whose
    fingerprint its checkpoints carry; the layer refuses in tune's words."""
    from jaxchair.cli.tune import build_tune_job
    from jaxchair.io import LOCK_FILE, FolderError, fingerprint
    from jaxchair.studies import _durable

    out = tmp_path / "run"
    job = build_tune_job(cli_module.build_parser().parse_args([*TINY, "--out", str(out)]))
    rules = tune_lib.tune_rules()
    assert rules.command == "jaxchair tune" and rules.inventory.recognises("checkpoint.npz")
    with _durable.open_run(out, rules, job, job.to_dict(), resume=False, overwrite=False) as kept:
        assert kept == job.to_dict() and (out / LOCK_FILE).exists()
    assert json.loads((out / "job.json").read_text()) == job.to_dict()
    with pytest.raises(FolderError, match=r"^--out .* already holds a tuning run of qsmc"):
        tune_lib.check_out_folder(out, job, overwrite=False)
    with _durable.open_run(out, rules, job, {}, resume=True, overwrite=False) as kept:
        assert kept == json.loads((out / "job.json").read_text())  # the stored document
        assert fingerprint(kept) == tune_lib.job_fingerprint(out, job, resume=True)
    (out / "job.json").unlink()
    (out / "gains.json").write_text("{}")
    with pytest.raises(FolderError, match="holds files of a tuning run .* but no job.json"):
        tune_lib.check_out_folder(out, job, overwrite=False)
    with pytest.raises(FolderError, match=r"^--resume: nothing to resume .*\(no job.json\)$"):
        tune_lib.check_out_folder(out, job, overwrite=False, resume=True)


# -- resume equals the uninterrupted search ------------------------------------------------


@pytest.mark.slow
def test_cmaes_resumed_from_its_checkpoint_equals_the_uninterrupted_search():
    """Resumed from the state it checkpointed after two generations (what a kill there
    leaves on disk), CMA-ES ends with the uninterrupted search's gains, best record and
    history: its strategy is rebuilt by replaying the stored generations. Resumed from its
    last state it is done at once, with the same result. (The gradient search's resume is
    the kill test's below.)"""
    enable_compilation_cache()  # both runs compile the same programs once
    settings = tune_lib.TuneSettings(steps=4, batch=4, validation=4, eval_every=2, seed=1)
    objective = tune_lib.TuneObjective(verdict="tracking")

    def run(**more):
        return tune_lib.cmaes_search(
            jc.pendulum(),
            jc.qsmc(),
            budget=4 * 6 * 4 * 50,  # four generations of 6 candidates x 4 scenarios x 50 steps
            popsize=6,
            per_candidate=4,
            box=BOX,
            settings=settings,
            config=jc.SimConfig(T=0.05),
            objective=objective,
            **more,
        )

    saved: list[tune_lib.SearchState] = []
    full = run(on_checkpoint=saved.append)
    assert [len(state.history) for state in saved] == [1, 2, 3, 4, 5]
    resumed = run(resume=saved[1])
    assert _strip(resumed.history) == _strip(full.history)
    assert resumed.gains == full.gains and resumed.best["step"] == full.best["step"]
    done = run(resume=saved[-1])
    assert _strip(done.history) == _strip(full.history) and done.gains == full.gains
    # Kept by the validated tracking fraction within limits (then the objective).
    validated = [r for r in full.history if "val_objective" in r]
    key = tune_lib.selection_key(objective)
    assert key == "val_tracking_within_limits"
    assert full.best == max(validated, key=lambda r: (r[key], -r["val_objective"]))
    with pytest.raises(tune_lib.ResumeError):
        run(resume=saved[1]._replace(stale=-1))


@pytest.mark.slow
def test_tune_resumed_after_a_kill_equals_an_uninterrupted_run(tmp_path, capsys):
    full = tmp_path / "full"
    assert main([*TINY, "--out", str(full)]) == 0
    capsys.readouterr()
    killed = tmp_path / "killed"
    kill_when([*TINY, "--out", str(killed)], (killed / "checkpoint.npz").exists)
    assert not (killed / "summary.json").exists()
    stopped, _ = _read_checkpoint(killed / "checkpoint.npz")
    # Killed after its first step, long before its 13th record: mid-gradient.
    assert 1 <= len(stopped.history) < 13, len(stopped.history)
    resumed = cli(*TINY, "--out", str(killed), "--resume")
    assert resumed.returncode == 0, resumed.stderr
    assert "resuming the gradient search" in resumed.stderr

    def read(folder: Path, name: str):
        return json.loads((folder / name).read_text())

    assert read(killed, "gains.json") == read(full, "gains.json")
    assert _strip(read(killed, "history.json")) == _strip(read(full, "history.json"))
    a, b = read(killed, "summary.json"), read(full, "summary.json")
    assert a["verdict"] == "tracking"
    assert set(a["methods"]) == {"paper", "tuned"}
    for label in a["methods"]:
        held = a["methods"][label]["heldout"]
        assert held == b["methods"][label]["heldout"], label
        assert 0 <= held["tracking_within_limits"] <= held["tracking"] <= held["balanced"]
    report = (killed / "report.md").read_text()
    assert "held-out tracking within limits" in report and "Target verdict: tracking" in report


# -- the tracking target ---------------------------------------------------------------------


@pytest.mark.slow
def test_tracking_target_adds_the_final_speed_term_and_judges_tracking():
    model, controller = jc.conventional(), jc.hsmc()
    inputs = tune_lib.sample_box(jax.random.PRNGKey(0), BOX, 3, jnp.float64)
    scenarios = tune_lib.scenarios_from_inputs(model, inputs, dtype=jnp.float64)
    config = jc.SimConfig(T=0.2)
    out = {}
    for target in ("balanced", "tracking"):
        objective = tune_lib.TuneObjective(verdict=target)
        out[target] = jax.jit(tune_lib.evaluate_fn(model, controller, objective, config))(
            controller.default_gains, scenarios
        )
    (cb, mb, okb), (ct, mt, okt) = out["balanced"], out["tracking"]
    error = np.asarray(mt.final_speed_error)
    band = TRACKING_REL * 10.0 + TRACKING_ABS
    expected = 5.0 * np.log1p((error / band) ** 2)  # w_tracking's default
    np.testing.assert_allclose(np.asarray(ct) - np.asarray(cb), expected, rtol=1e-9, atol=1e-12)
    assert np.all(expected > 0)  # 0.2 s is too short to reach the speed: the term is live
    torque_ok = np.asarray(mb.peak_abs_tau_w) <= 150.0
    np.testing.assert_array_equal(okb, np.asarray(mb.balanced) & torque_ok)
    np.testing.assert_array_equal(okt, np.asarray(mt.tracking) & torque_ok)
    with pytest.raises(ValueError, match="verdict"):
        tune_lib.TuneObjective(verdict="upright")


def test_a_damaged_or_foreign_checkpoint_is_a_warning_and_another_device_count_refused(
    tmp_path, capsys
):
    from jaxchair.io import FolderError

    job = tune_lib.TuneJob(baseline="none", heldout=(0, 0))

    def run_of(job, resume=True):
        return _Run(job, tmp_path, None, None, None, {}, lambda msg: None, resume)

    state = tune_lib.SearchState(
        history=[{"step": 0, "val_objective": float("nan")}],
        best=0,
        stale=0,
        arrays={"params": np.arange(3.0), "opt_000": np.int32(1)},
    )
    _save_checkpoint(run_of(job), "")(state)
    loaded = _load_checkpoint(run_of(job), "")
    assert np.isnan(loaded.history[0]["val_objective"])  # NaN comes back as NaN
    assert loaded.best == 0 and loaded.arrays["opt_000"].dtype == np.int32
    np.testing.assert_array_equal(loaded.arrays["params"], state.arrays["params"])
    assert _load_checkpoint(run_of(job, resume=False), "") is None
    capsys.readouterr()
    # Another job's checkpoint: that search starts again, said in one warning line.
    other = tune_lib.TuneJob(baseline="none", heldout=(0, 0), risk="cvar:0.5")
    assert _load_checkpoint(run_of(other), "") is None
    assert "its job is" in capsys.readouterr().err
    # Another device count: refused, since the batch would sum in another order.
    path = tmp_path / "checkpoint.npz"
    good = path.read_bytes()
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    doc = json.loads(str(arrays["_identity"]))
    doc["devices"] += 1
    text = json.dumps(doc)
    arrays["_identity"] = np.asarray(text)
    from jaxchair.io import checksum

    body = {k: v for k, v in arrays.items() if k.startswith("state_")}
    arrays["_checksum"] = np.asarray(checksum(text, body))
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)
    with pytest.raises(FolderError, match="--host-devices"):
        _load_checkpoint(run_of(job), "")
    # A flipped bit in the log-gains: damaged, a warning, and the search starts again.
    damaged = bytearray(good)
    damaged[good.index(np.arange(3.0).tobytes()) + 9] ^= 0x01
    path.write_bytes(bytes(damaged))
    assert _load_checkpoint(run_of(job), "") is None
    assert "is damaged" in capsys.readouterr().err
