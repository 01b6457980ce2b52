"""The durable-folder code stands on its own: io imports nothing above it, every command's
inventory lives with its command, and the layer's lock and clean-up serve every study."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import jaxchair.io as jio
from jaxchair.io import FolderError, Inventory, chunk_name, chunk_pattern
from jaxchair.studies import _durable
from jaxchair.studies.boundary import boundary_folder, boundary_inventory, check_boundary_folder
from jaxchair.studies.sweep import sweep_inventory

from ..helpers import hold_lock

IO = Path(jio.__file__).parent
ABOVE_IO = ("jaxchair.plotting", "jaxchair.studies", "jaxchair.bench", "jaxchair.cli")


def _imports(path: Path) -> list[str]:
    names = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            names.append(node.module)
        elif isinstance(node, ast.Import):
            names += [a.name for a in node.names]
    return names


@pytest.mark.parametrize("path", sorted(IO.glob("*.py")), ids=lambda p: p.name)
def test_io_imports_nothing_above_io(path):
    above = [n for n in _imports(path) if n.startswith(ABOVE_IO) or n == "jaxchair"]
    assert above == [], f"{path.name} imports {above}"


def test_chunk_names_are_those_of_the_controllers_given():
    is_chunk = chunk_pattern(("hsmc", "qsmc"))
    assert is_chunk(chunk_name("hsmc", 3)) and is_chunk("qsmc-1234567.npz")
    for name in ("lqr-000001.npz", "hsmc-00001.npz", "hsmc-000001.npy", "hsmc000001.npz"):
        assert not is_chunk(name)
    assert sweep_inventory().folders["chunks"].recognises(chunk_name("hsmc", 0))


def test_guarded_cleans_temporary_files_and_keeps_results(tmp_path):
    inventory = Inventory("study", frozenset({"result.nc"}))
    (tmp_path / "result.nc").write_text("an earlier result")
    (tmp_path / ".result.nc.123.tmp").write_text("a killed write")
    with _durable.guarded(tmp_path, inventory, "jaxchair study", results=False) as out:
        assert sorted(p.name for p in out.iterdir()) == [".jaxchair.lock", "result.nc"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result.nc"]
    with _durable.guarded(tmp_path, inventory, "jaxchair study", results=True):
        assert not (tmp_path / "result.nc").exists()


def test_guarded_refuses_foreign_content_and_a_second_writer(tmp_path):
    inventory = Inventory("study", frozenset({"result.nc"}))
    (tmp_path / "notes.txt").write_text("the user's")
    with pytest.raises(FolderError, match="'notes.txt'"):
        _durable.check_guarded(tmp_path, inventory)
    with (
        pytest.raises(FolderError, match="'notes.txt'"),
        _durable.guarded(tmp_path, inventory, "jaxchair study", results=True),
    ):
        pass
    assert (tmp_path / "notes.txt").exists()
    (tmp_path / "notes.txt").unlink()
    holder = hold_lock(tmp_path)
    try:
        with pytest.raises(FolderError, match="in use by another jaxchair run"):
            _durable.check_guarded(tmp_path, inventory)
    finally:
        holder.kill()
        holder.wait()


def test_a_boundary_folder_is_checked_and_held_by_the_layer(tmp_path):
    folder = tmp_path / "boundary"
    assert check_boundary_folder(folder) is False  # absent: nothing there yet
    with boundary_folder(folder):
        assert (folder / ".jaxchair.lock").exists()
        (folder / "boundary.nc").write_text("a boundary")
    assert check_boundary_folder(folder) is True
    assert boundary_inventory().recognises("boundary_map.png")
    (folder / "extra.png").write_text("")
    with pytest.raises(FolderError, match="boundary does not write"):
        check_boundary_folder(folder)


def test_a_run_folder_names_its_study_in_messages(tmp_path):
    rules = _durable.Rules("study", "jaxchair study", "jaxchair-study", sweep_inventory(), "h")
    (tmp_path / "sweep.nc").write_text("")
    with pytest.raises(FolderError, match="has study files .* but no run.json"):
        _durable.stored_chunk_size(tmp_path, rules, object(), resume=False, overwrite=False)
    with pytest.raises(FolderError, match="nothing to resume"):
        _durable.stored_chunk_size(tmp_path / "absent", rules, object(), True, False)
