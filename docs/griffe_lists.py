"""A Griffe extension for the API reference: docstring lists render as lists.

jaxchair's docstrings start a list right under its title line (`Arguments:`, `Fields:`),
as it reads in a terminal. Markdown starts a list only after a blank line, so this adds
one before the first item of each such list (outside code fences), and sets the title line
in bold; the source is unchanged.
"""

from __future__ import annotations

import re
from typing import Any

import griffe

_ITEM = re.compile(r"(- |\* |\d+\. )")
_TITLE = re.compile(r"(Arguments|Fields|Returns):")


def with_list_breaks(text: str) -> str:
    """`text` with a blank line before each list that follows a paragraph line directly, and
    each `Arguments:`-style title line in bold."""
    out: list[str] = []
    in_fence = in_list = False
    for line in text.split("\n"):
        if line.lstrip().startswith("```"):
            in_fence = not in_fence
        elif not in_fence:
            if _ITEM.match(line):
                if not in_list and out and out[-1].strip():
                    out.append("")
                in_list = True
            elif not line.strip() or not line.startswith(" "):
                in_list = False  # a blank or an unindented line ends the list
                if _TITLE.fullmatch(line):
                    line = f"**{line}**"
        out.append(line)
    return "\n".join(out)


class ListBreaks(griffe.Extension):
    """Apply `with_list_breaks` to every docstring once the package is loaded."""

    def on_object(self, *, obj: griffe.Object, **kwargs: Any) -> None:
        if obj.docstring is not None:
            obj.docstring.value = with_list_breaks(obj.docstring.value)
