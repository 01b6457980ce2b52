"""The README, the front door: its links resolve and its two commands are the ones CI runs."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
README = (ROOT / "README.md").read_text()


def test_readme_links_resolve():
    targets = re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", README)
    missing = [t for t in targets if "://" not in t and not (ROOT / t).exists()]
    assert not missing, f"README.md links to missing files {missing}"


def test_readme_holds_the_two_commands():
    assert (
        "python3 -m venv .venv && .venv/bin/pip install . && .venv/bin/jaxchair reproduce" in README
    )
    assert ".venv/bin/python -m pytest -n 2\n" in README  # .ci/run runs the README's command
