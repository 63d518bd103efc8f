"""The documentation holds together: every relative link and image in README.md and
docs/**/*.md names a file in the repository, and no JSON under docs/ holds an absolute path
(a machine's own folder means nothing to a reader; paths are stored relative to the output
directory of the command that wrote them)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
DATA = sorted((ROOT / "docs").rglob("*.json"))

# [text](target) and ![alt](target), the target up to the first space or closing parenthesis
# (an optional "title" after it is ignored); code blocks and inline code are left out
LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+[\"'][^)]*[\"'])?\s*\)")
CODE = re.compile(r"^[ \t]*(```|~~~).*?^[ \t]*\1|`[^`\n]*`", re.MULTILINE | re.DOTALL)
ABSOLUTE = re.compile(r"^(/|[A-Za-z]:[\\/]|\\\\)")


def links(text: str) -> list[str]:
    """The relative targets of the Markdown links and images in ``text``, without their
    #fragment (web addresses, mail links and pure #anchors left out)."""
    targets = []
    for target in LINK.findall(CODE.sub("", text)):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target, re.IGNORECASE) or target.startswith("#"):
            continue
        targets.append(target.split("#", 1)[0])
    return targets


def broken_links(page: Path) -> list[str]:
    return [t for t in links(page.read_text()) if not (page.parent / t).exists()]


def absolute_paths(value, where: str = "") -> list[str]:
    """Every string in a JSON value (walked recursively) that is an absolute file path:
    a leading / or \\\\, or a Windows drive."""
    if isinstance(value, str):
        return [f"{where}: {value!r}"] if ABSOLUTE.match(value) else []
    if isinstance(value, dict):
        return [hit for k, v in value.items() for hit in absolute_paths(v, f"{where}.{k}")]
    if isinstance(value, list):
        return [hit for i, v in enumerate(value) for hit in absolute_paths(v, f"{where}[{i}]")]
    return []


def _name(path: Path) -> str:
    return str(path.relative_to(ROOT))


def test_the_link_finder_sees_what_it_must():
    text = (
        "![a](images/a.png) [b](docs/b.md#part) [c](https://x.org/c.png) [d](#anchor)\n"
        '[e](e.md "title") [f](mailto:x@y.org) `[h](inline/code.md)`\n'
        "  ```\n  [g](inside/code.md)\n  ```\n"
    )
    assert links(text) == ["images/a.png", "docs/b.md", "e.md"]
    assert absolute_paths({"files": ["/work/runs/a.png", "b.png", "C:\\runs\\c.png"]}) == [
        ".files[0]: '/work/runs/a.png'",
        ".files[2]: 'C:\\\\runs\\\\c.png'",
    ]
    assert absolute_paths({"unit": "kJ/mol/nm^3", "ratio": "a/b", "n": 3}) == []


@pytest.mark.parametrize("page", PAGES, ids=_name)
def test_every_relative_link_and_image_resolves(page):
    assert broken_links(page) == [], f"{_name(page)} links to files that do not exist"


@pytest.mark.parametrize("path", DATA, ids=_name)
def test_no_json_under_docs_holds_an_absolute_path(path):
    assert absolute_paths(json.loads(path.read_text())) == [], (
        f"{_name(path)} holds absolute paths: store them relative to the output directory"
    )
