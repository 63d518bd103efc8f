"""Every Python block of the README and of the docs pages that teach the Python API runs as
written (with step counts cut to a few steps)."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [
    ROOT / "README.md",
    *(ROOT / "docs" / p for p in ("python-api.md", "flows.md", "scenes.md")),
]
BLOCKS = [
    (page.relative_to(ROOT).as_posix(), k, block)
    for page in PAGES
    for k, block in enumerate(re.findall(r"```python\n(.*?)```", page.read_text(), re.S))
]


def test_the_pages_have_python_examples():
    assert {page for page, _, _ in BLOCKS} == {p.relative_to(ROOT).as_posix() for p in PAGES}
    assert len(BLOCKS) >= 7


@pytest.mark.parametrize(("page", "k", "block"), BLOCKS, ids=[f"{p}:{k}" for p, k, _ in BLOCKS])
def test_a_python_block_runs(page, k, block, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code = re.sub(r"\.step\(\d+\)", ".step(5)", block)
    code = re.sub(r"steps=\d+", "steps=5", code)
    code = re.sub(r"(TrajectoryWriter\([^,]+, )\d+", r"\g<1>1", code)  # frames in 5 steps
    code = code.replace('"examples/', f'"{ROOT}/examples/')
    exec(compile(code, f"{page} block {k}", "exec"), {})
