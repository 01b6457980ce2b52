"""`jaxchair plot`: the folder rules (a user's files are never replaced, links never
followed), datasets that are not a sweep's refused in one line, and the maps it draws
(title, legend inside the figure, `tracking` beside `balanced`).

The datasets are made from chosen verdicts (`to_dataset`), not computed: nothing compiles.
"""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path

import matplotlib
import numpy as np
import pytest

import jaxchair as jc
from jaxchair.cli import main
from jaxchair.io import run_file_body
from jaxchair.plotting import (
    SWEEP_FIGURE_FILES,
    TRACKING_OUTCOMES,
    outcome_codes,
    plot_boundary_map,
    plot_stability_map,
    sweep_summary_lines,
)
from jaxchair.sim._metrics import METRIC_FLAG_MEANINGS, METRIC_NAMES
from jaxchair.studies.sweep import (
    PLOT_RECORD,
    SWEEP_FORMAT,
    sample_points,
    save_dataset,
    to_dataset,
)

matplotlib.use("Agg")

T = 0.05
# Outcome codes as TRACKING_OUTCOMES orders them: 0 tracking ... 5 diverged.
CODES = np.array([0, 1, 2, 3, 4, 5])


def sweep_dataset(controllers=("qsmc",), codes=CODES, tracking=True):
    spec = jc.SweepSpec(
        controllers=controllers,
        grid=(jc.GridAxis("theta_b0", -0.2, 0.2, 3), jc.GridAxis("delta_m_b", -10.0, 10.0, 2)),
        fixed={"omega_d": 4.0},
        config=jc.SimConfig(T=T),
    )
    n = spec.n_points
    rng = np.random.default_rng(0)
    metrics = {}
    for c in controllers:
        code = np.resize(codes, n)
        m = {k: rng.random(n) for k in METRIC_NAMES if k not in METRIC_FLAG_MEANINGS}
        m.update(
            tracking=code == 0,
            balanced=code <= 1,
            pendulum_overrun=code == 3,
            fell=code >= 4,
            diverged=code == 5,
            invalid_input=np.zeros(n, bool),
        )
        metrics[c] = m
    ds = to_dataset(spec, sample_points(spec), metrics, {})
    return ds if tracking else ds.drop_vars("tracking")


def sweep_folder(path: Path, ds=None) -> Path:
    """A sweep's folder as `run_sweep` leaves it: its run file and dataset."""
    ds = sweep_dataset() if ds is None else ds
    path.mkdir(parents=True)
    body = {"spec": json.loads(ds.attrs["spec"]), "chunk_size": 6}
    (path / "run.json").write_text(json.dumps(run_file_body(SWEEP_FORMAT, body)))
    save_dataset(ds, path / "sweep.nc")
    return path


@pytest.fixture(scope="module")
def sweep(tmp_path_factory) -> Path:
    return sweep_folder(tmp_path_factory.mktemp("plot") / "sweep")


@pytest.fixture
def quick_pictures(monkeypatch):
    """Stand-in pictures (where plot writes does not depend on what it draws), so a test of
    the folder rules runs without drawing; other tests draw the real ones."""
    import jaxchair.plotting as plotting

    def render(ds, x=None, y=None):
        return {name: f"{name} over {x}, {y}".encode() for name in SWEEP_FIGURE_FILES}

    monkeypatch.setattr(plotting, "render_sweep_figures", render)


def plot(capsys, *argv) -> tuple[int, str, str]:
    code = main(["plot", *map(str, argv)])
    out, err = capsys.readouterr()
    return code, out, err


def refused(code: int, err: str, needle: str) -> bool:
    return code == 2 and len(err.strip().splitlines()) == 1 and needle in err


# -- where plot writes ------------------------------------------------------------------


def test_a_users_files_are_never_replaced(capsys, sweep, tmp_path, quick_pictures):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "summary.txt").write_text("my notes\n")
    (mine / "stability_map.png").write_bytes(b"my picture")
    code, _, err = plot(capsys, sweep, "--out", mine)
    assert refused(code, err, "files jaxchair plot did not write"), err
    assert "'stability_map.png', 'summary.txt'" in err
    assert (mine / "summary.txt").read_text() == "my notes\n"
    assert (mine / "stability_map.png").read_bytes() == b"my picture"
    assert sorted(p.name for p in mine.iterdir()) == ["stability_map.png", "summary.txt"]
    # Any other entry, too: plot writes only into a new, empty or earlier plot's folder.
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.md").write_text("x")
    code, _, err = plot(capsys, sweep, "--out", other)
    assert refused(code, err, "notes.md"), err
    assert [p.name for p in other.iterdir()] == ["notes.md"]


def test_plot_redraws_its_own_folder_and_notices_an_edit(capsys, sweep, tmp_path, quick_pictures):
    out = tmp_path / "maps"
    code, stdout, err = plot(capsys, sweep, "--out", out)
    assert code == 0 and err == "", err
    assert "qsmc: balanced" in stdout
    assert sorted(p.name for p in out.iterdir()) == sorted({*SWEEP_FIGURE_FILES, PLOT_RECORD})
    record = json.loads((out / PLOT_RECORD).read_text())
    assert record["format"] == "jaxchair-plot" and set(record["files"]) == set(SWEEP_FIGURE_FILES)
    assert all(len(hashes) == 1 for hashes in record["files"].values())
    # Its own files, redrawn (over other axes).
    assert plot(capsys, sweep, "--out", out, "--x", "delta_m_b", "--y", "theta_b0")[0] == 0
    assert (out / "summary.txt").read_text() == "summary.txt over delta_m_b, theta_b0"
    (out / "summary.txt").write_text("edited by hand\n")
    code, _, err = plot(capsys, sweep, "--out", out)
    assert refused(code, err, "changed since jaxchair plot wrote them ('summary.txt')"), err
    assert (out / "summary.txt").read_text() == "edited by hand\n"


def test_a_killed_plot_leaves_a_folder_the_next_plot_takes(
    capsys, sweep, tmp_path, monkeypatch, quick_pictures
):
    import jaxchair.plotting as plotting

    out = tmp_path / "maps"
    assert plot(capsys, sweep, "--out", out)[0] == 0
    write = plotting.write_files

    def dies_after_one(folder, files):
        first = next(iter(files))
        write(folder, {first: files[first]})
        raise KeyboardInterrupt

    # Killed after one file of a redraw over other axes: that file is new, the rest old.
    monkeypatch.setattr(plotting, "write_files", dies_after_one)
    argv = ["plot", str(sweep), "--out", str(out), "--x", "delta_m_b", "--y", "theta_b0"]
    assert main(argv) == 130
    capsys.readouterr()
    assert (out / SWEEP_FIGURE_FILES[0]).read_bytes().endswith(b"theta_b0")
    monkeypatch.setattr(plotting, "write_files", write)
    code, _, err = plot(capsys, sweep, "--out", out)
    assert code == 0 and err == "", err


def test_links_are_never_written_through(capsys, sweep, tmp_path, quick_pictures):
    outside = tmp_path / "outside.png"
    outside.write_bytes(b"not yours")
    linked = tmp_path / "linked"
    linked.mkdir()
    (linked / "stability_map.png").symlink_to(outside)
    code, _, err = plot(capsys, sweep, "--out", linked)
    assert refused(code, err, "is a link"), err
    assert outside.read_bytes() == b"not yours"
    # Also in the sweep's own folder, where its pictures are otherwise redrawn in place.
    own = sweep_folder(tmp_path / "own")
    (own / "summary.txt").symlink_to(tmp_path / "outside.txt")
    code, _, err = plot(capsys, own)
    assert refused(code, err, "is a link"), err
    assert not (tmp_path / "outside.txt").exists()


def test_the_sweeps_own_folder_is_redrawn_in_place(capsys, tmp_path):
    own = sweep_folder(tmp_path / "own")
    (own / "notes.md").write_text("kept")
    code, _, err = plot(capsys, own)
    assert code == 0 and err == "", err
    assert (own / "stability_map.png").stat().st_size > 0 and not (own / PLOT_RECORD).exists()
    assert (own / "notes.md").read_text() == "kept"
    # Another sweep's folder is not this sweep's: refused, its files untouched.
    other = sweep_folder(tmp_path / "other")
    code, _, err = plot(capsys, own, "--out", other)
    assert refused(code, err, "run.json"), err
    assert not (other / "stability_map.png").exists()


# -- what plot reads --------------------------------------------------------------------


@pytest.mark.parametrize("name", ["balanced", "fell", "tracking"])
def test_a_verdict_that_is_not_boolean_is_not_a_sweep(capsys, tmp_path, name):
    ds = sweep_dataset()
    ds[name] = ds[name].astype(float)
    save_dataset(ds, tmp_path / "float.nc")
    code, _, err = plot(capsys, tmp_path / "float.nc", "--out", tmp_path / "maps")
    assert refused(code, err, "not a sweep dataset") and repr(name) in err, err
    assert not (tmp_path / "maps").exists()


def test_a_metric_that_is_not_numeric_is_not_a_sweep(capsys, tmp_path):
    ds = sweep_dataset()
    ds["energy_w"] = ds["energy_w"].astype(str)
    save_dataset(ds, tmp_path / "text.nc")
    code, _, err = plot(capsys, tmp_path / "text.nc", "--out", tmp_path / "maps")
    assert refused(code, err, "'energy_w'"), err


def test_drawing_warnings_do_not_reach_stderr(capsys, sweep, tmp_path, monkeypatch, recwarn):
    import jaxchair.plotting as plotting

    render = plotting.render_sweep_figures

    def warns(*args):
        warnings.warn("Tight layout not applied", UserWarning, stacklevel=1)
        np.median(np.array([np.nan]))
        return render(*args)

    monkeypatch.setattr(plotting, "render_sweep_figures", warns)
    code, _, err = plot(capsys, sweep, "--out", tmp_path / "maps")
    assert code == 0 and err == "", err
    # Under pytest a warning is recorded rather than printed: none may reach the record.
    assert not [w for w in recwarn if issubclass(w.category, (UserWarning, RuntimeWarning))]


def test_a_dataset_from_before_tracking_is_plotted_as_it_was(capsys, tmp_path):
    ds = sweep_dataset(tracking=False)
    save_dataset(ds, tmp_path / "old.nc")
    code, stdout, err = plot(capsys, tmp_path / "old.nc", "--out", tmp_path / "maps")
    assert code == 0 and err == "", err
    assert "tracking" not in stdout and "balanced 33.3% (2/6)" in stdout


# -- what the maps show -----------------------------------------------------------------


def _inside(fig, artist) -> bool:
    box = artist.get_window_extent(fig.canvas.get_renderer())
    return box.x0 >= 0 and box.y0 >= 0 and box.x1 <= fig.bbox.width and box.y1 <= fig.bbox.height


@pytest.mark.parametrize("controllers", [("qsmc",), ("hsmc", "qsmc"), ("lqr_pm",)])
def test_the_map_has_its_horizon_in_the_title_and_its_legend_inside(controllers):
    fig = plot_stability_map(sweep_dataset(controllers))
    fig.canvas.draw()
    title = fig._suptitle
    assert title.get_text().startswith(f"Outcome after T = {T:g} s"), title.get_text()
    assert "nan" not in title.get_text() and "omega_d = 4" in title.get_text()
    (legend,) = fig.legends
    assert [t.get_text() for t in legend.get_texts()] == list(TRACKING_OUTCOMES)
    assert _inside(fig, legend) and _inside(fig, title)
    for ax in fig.axes:  # neither overlaps a panel
        panel = ax.get_tightbbox(fig.canvas.get_renderer())
        assert panel.y0 >= legend.get_window_extent().y1
        assert panel.y1 <= title.get_window_extent().y0


def test_the_boundary_map_keeps_its_legend_inside_too():
    ds = sweep_dataset()
    boundary = ds.copy()
    boundary["boundary"] = (("controller", "delta_m_b", "transition"), [[[0.05], [np.nan]]])
    boundary["may_have_missed"] = (("controller", "delta_m_b"), [[False, True]])
    boundary.attrs.update(search_axis="theta_b0", tol=0.01)
    fig = plot_boundary_map(boundary, ds)
    fig.canvas.draw()
    assert fig.get_size_inches()[0] == 7.5
    assert all(_inside(fig, legend) for legend in fig.legends)
    assert _inside(fig, fig._suptitle)


def test_tracking_stands_beside_balanced():
    ds = sweep_dataset(("hsmc", "qsmc"))
    codes = outcome_codes(ds).sel(controller="qsmc").values.ravel()
    assert list(codes) == list(CODES)  # each verdict where it was put
    assert list(outcome_codes(ds, tracking=False).sel(controller="qsmc").values.ravel()) == [
        0,
        0,
        1,
        2,
        3,
        4,
    ]
    lines = sweep_summary_lines(ds)
    assert lines[0].startswith("hsmc: balanced 33.3% (2/6), tracking 16.7% (1/6), fell 33.3%")
    fig = plot_stability_map(ds)
    assert "16.7% tracking" in fig.axes[0].get_title()


def test_a_long_title_wraps_inside_the_figure():
    ds = sweep_dataset()
    spec = json.loads(ds.attrs["spec"])
    spec["fixed"] = {f"input_{i}": float(i) for i in range(12)}
    ds.attrs["spec"] = json.dumps(spec)
    fig = plot_stability_map(ds)
    fig.canvas.draw()
    assert "\n" in fig._suptitle.get_text() and _inside(fig, fig._suptitle)


def test_paths_the_file_system_cannot_take_are_refused_before_plotting(capsys, sweep, tmp_path):
    for out, needle in (
        (tmp_path / ("x" * 300), "300 bytes long"),
        (Path(os.fsdecode(bytes(tmp_path)) + "/" + os.fsdecode(b"\xff\xfe")), "UTF-8"),
    ):
        code, _, err = plot(capsys, sweep, "--out", out)
        assert refused(code, err, needle), err
