"""Every Python block of the README runs as written (with step counts cut to a few steps)."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
BLOCKS = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)


def test_readme_has_python_examples():
    assert len(BLOCKS) >= 3


@pytest.mark.parametrize("k", range(len(BLOCKS)))
def test_readme_block_runs(k, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code = re.sub(r"\.step\(\d+\)", ".step(5)", BLOCKS[k])
    code = re.sub(r"steps=\d+", "steps=5", code)
    code = re.sub(r"(TrajectoryWriter\([^,]+, )\d+", r"\g<1>1", code)  # frames in 5 steps
    code = code.replace('"examples/', f'"{ROOT}/examples/')
    exec(compile(code, f"README block {k}", "exec"), {})
