"""Checks of the NetCDF files jaxchair writes against the CF conventions (CF-1.10).

`cf_report` runs the IOOS compliance checker's `cf:1.10` suite (PyPI `compliance-checker`;
its units come from `cf_units`, whose wheels carry the UDUNITS-2 library, so no system
package is needed). `assert_cf_file` asserts it finds no error and no failing check, and
adds what the checker leaves to heuristics: every variable has a `long_name` and `units`
that UDUNITS parses (flags and string labels have none), booleans are 0/1 flags, and no
coordinate has a `_FillValue`.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import cf_units
import netCDF4
import numpy as np
from compliance_checker.runner import CheckSuite

SUITE = "cf:1.10"
_suite: CheckSuite | None = None


def cf_report(path: str | Path) -> dict[str, list[str]]:
    """The checker's findings for `path` at every priority: `errors` (high), `warnings`
    (medium), `info` (low), and `exceptions`: checks that crashed (their name and error)."""
    global _suite
    if _suite is None:
        with warnings.catch_warnings():  # its deprecated SOS checkers, which we do not run
            warnings.simplefilter("ignore", DeprecationWarning)
            CheckSuite.load_all_available_checkers()
        _suite = CheckSuite()
    ds = _suite.load_dataset(str(path))
    try:
        ((results, crashed),) = _suite.run_all(ds, [SUITE]).values()
    finally:
        ds.close()
    report: dict[str, list[str]] = {"errors": [], "warnings": [], "info": [], "exceptions": []}
    level = {3: "errors", 2: "warnings", 1: "info"}
    for result in _suite.build_structure(SUITE, results, str(path), 1)["all_priorities"]:
        score, possible = result.value
        if score < possible:
            report[level[result.weight]] += [f"{result.name}: {m}" for m in result.msgs]
    report["exceptions"] = [f"{name}: {exc!r}" for name, (exc, _) in crashed.items()]
    return report


def _coordinates(ds: netCDF4.Dataset) -> set[str]:
    names = {name for name, v in ds.variables.items() if v.dimensions == (name,)}
    for v in ds.variables.values():
        names.update(getattr(v, "coordinates", "").split())
    return names


def assert_cf_file(path: str | Path) -> dict[str, list[str]]:
    """Assert that `path` is a clean CF-1.10 file of jaxchair's; returns the checker's report
    (which then holds no errors, warnings, infos or crashed checks)."""
    report = cf_report(path)
    assert report == {"errors": [], "warnings": [], "info": [], "exceptions": []}, report
    with netCDF4.Dataset(path) as ds:
        assert ds.getncattr("Conventions") == "CF-1.10"
        for attr in ("title", "history", "references"):
            assert str(ds.getncattr(attr)).strip(), attr
        assert ds.getncattr("source").startswith("jaxchair ")
        coordinates = _coordinates(ds)
        for name, var in ds.variables.items():
            attrs = set(var.ncattrs())
            assert "long_name" in attrs, name
            if name in coordinates:
                assert "_FillValue" not in attrs, f"coordinate {name} has a _FillValue"
            if var.dtype is str:  # a string label (CF §6.1)
                assert name.endswith("_name") and var.dimensions == (name[:-5],), name
            elif "flag_meanings" in attrs:  # a boolean, as a CF flag
                assert var.dtype == np.int8, (name, var.dtype)
                np.testing.assert_array_equal(var.getncattr("flag_values"), [0, 1])
                assert len(var.getncattr("flag_meanings").split()) == 2, name
                assert "units" not in attrs, name
                values = np.asarray(var[...])
                assert np.isin(values, [0, 1]).all(), name
            else:
                assert "units" in attrs, f"{name} has no units"
                cf_units.Unit(var.getncattr("units"))  # UDUNITS parses it
            if "_FillValue" in attrs:  # only NaN marks missing values
                assert np.isnan(var.getncattr("_FillValue")), name
    return report
