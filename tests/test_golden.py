"""Every golden output (tests/golden/cases.py) is what the recorded commit gave, bit for bit.

Bits are promised on the kind of CPU the goldens were recorded on (XLA compiles for the
host's vector units); elsewhere the numbers must agree to 1e-12 and every verdict exactly.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

GOLDEN = Path(__file__).parent / "golden"
sys.path.insert(0, str(GOLDEN))

from cases import cases, machine, produce  # noqa: E402

# Every test here compiles whole studies or runs subprocesses: `-m "not slow"` skips them.
pytestmark = [pytest.mark.slow, pytest.mark.cli]

MARGINS = ("fall", "balanced", "tracking", "pendulum", "torque")
META = json.loads((GOLDEN / "goldens.json").read_text())
# Inputs added after the goldens were recorded (the world beyond the paper: SPEC), which a
# case may now also write; each must be at its default, zero, where the paper's numbers stand.
ADDED = (["params", "slope"], ["params", "lean"])
VERDICTS = ("fell", "diverged", "balanced", "pendulum_overrun", "balanced_within_limits")
# Metrics judged from the recorded ones (SPEC's `tracking`, each verdict's margin, the
# traced-input flag), added since: each is checked against its recorded ingredients.
JUDGED = ("tracking", "invalid_input", *(f"margin_{v}" for v in MARGINS))


@pytest.fixture(scope="module")
def stored() -> dict[str, np.ndarray]:
    with np.load(GOLDEN / "goldens.npz", allow_pickle=False) as data:
        return {k: data[k] for k in data.files}


@pytest.mark.parametrize("name", [name for name, _, _ in cases()])
def test_golden_case_is_unchanged(tmp_path, stored, name):
    now = produce(sys.executable, tmp_path, only=[name])
    recorded = {k: v for k, v in stored.items() if k == name or k.startswith(f"{name}/")}
    assert recorded, f"no golden recorded for {name}"
    added = {k for k in set(now) - set(recorded) if k.rsplit("/", 2)[-2:] in ADDED}
    for key in added:  # inputs that came later, at the paper's values
        assert now[key] == 0, f"{key} = {now[key]}: an input added since, not at its default"
    judged = {k for k in set(now) - set(recorded) if k.rsplit("/", 1)[-1] in JUDGED}
    _check_judged(now, recorded, judged)
    added |= judged
    assert sorted(set(now) - added) == sorted(recorded), (
        "the case writes other numbers than were recorded"
    )
    same_machine = machine() == META["machine"]
    for key, want in recorded.items():
        got = now[key]
        assert got.shape == want.shape, key
        if same_machine or key.rsplit("/", 1)[-1] in VERDICTS:
            np.testing.assert_array_equal(
                got, want, err_msg=f"{key} (recorded at {META['commit'][:12]})"
            )
        else:
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12, err_msg=key)


def _check_judged(now: dict, recorded: dict, judged: set[str]) -> None:
    """The judged metrics added since agree with the recorded verdicts they refine: each
    margin's sign is its verdict, `tracking` implies `balanced`, no input was invalid."""
    for key in sorted(judged):
        prefix, name = key.rsplit("/", 1)

        def old(metric: str, prefix: str = prefix) -> np.ndarray:
            return recorded[f"{prefix}/{metric}"].astype(bool)

        value = now[key]
        if name == "invalid_input":
            assert not value.astype(bool).any(), key
        elif name == "tracking":
            assert not (value.astype(bool) & ~old("balanced")).any(), key
        elif name == "margin_fall":
            np.testing.assert_array_equal(value <= 0, old("fell"), err_msg=key)
        elif name == "margin_balanced":
            np.testing.assert_array_equal(value > 0, old("balanced"), err_msg=key)
        elif name == "margin_tracking":
            np.testing.assert_array_equal(value >= 0, now[f"{prefix}/tracking"] > 0, err_msg=key)
        elif name == "margin_pendulum":
            np.testing.assert_array_equal(value < 0, old("pendulum_overrun"), err_msg=key)
