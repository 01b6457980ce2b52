"""The figure gallery shows every committed figure, each with a command that draws it."""

from pathlib import Path

DOCS = Path(__file__).resolve().parents[2] / "docs"


def test_gallery_shows_every_committed_figure():
    gallery = (DOCS / "gallery.md").read_text()
    missing = [p.name for p in sorted(DOCS.glob("*.png")) if f"]({p.name})" not in gallery]
    assert not missing, f"docs/gallery.md does not show {missing}"


def test_every_gallery_section_has_a_command():
    sections = (DOCS / "gallery.md").read_text().split("\n## ")[1:]
    for section in sections:
        assert "```bash\n" in section, f"gallery section {section.splitlines()[0]!r} has no command"
