"""A size beyond the machine is refused before anything is allocated, naming the count, the
memory and what asked for it; a type that would get no beads is an error or a warning."""

from __future__ import annotations

import json

import pytest

import openmm_dpd as dpd
from openmm_dpd import _memory
from openmm_dpd.cli import main
from openmm_dpd.scene import PairSpec, Scene, SceneError, TypeSpec, bead_plan, build

GIB = 2**30


@pytest.fixture
def machine_of_24_gib(monkeypatch):
    """The project's machine, whatever machine runs the tests."""
    monkeypatch.setattr(_memory, "available_bytes", lambda: 24 * GIB)


@pytest.mark.parametrize(
    ("argv", "flag", "count"),
    [
        pytest.param(["--box", "1e6"], "--box 1e+06", "3e+18 beads", id="box 1e6"),
        pytest.param(["--density", "1e9"], "--density 1e+09", "1e+12 beads", id="density 1e9"),
        pytest.param(["--box", "400"], "--box 400", "192,000,000 beads", id="box 400 (a typo)"),
    ],
)
def test_cli_refuses_a_fluid_beyond_the_machine(capsys, machine_of_24_gib, argv, flag, count):
    code = main(["fluid", *argv, "--steps", "5"])
    captured = capsys.readouterr()
    assert code == 2
    assert "Traceback" not in captured.err
    message = captured.err
    assert message.startswith("openmm-dpd: error:")
    assert flag in message and count in message and "GiB" in message, message
    assert "building" not in captured.out  # refused before anything was built


def test_box_400_needs_more_than_the_machine_and_says_how_much(capsys, machine_of_24_gib):
    main(["fluid", "--box", "400", "--steps", "5"])
    err = capsys.readouterr().err
    # 1.92e8 beads at 2 KiB each: 366 GiB, against the 24 GiB the machine has
    assert "about 366 GiB" in err and "24 GiB" in err, err


def test_the_bead_count_is_printed_before_anything_is_built(capsys):
    code = main(["fluid", "--box", "5", "--steps", "2", "--equilibrate", "0",
                 "--platform", "Reference"])  # fmt: skip
    first_line = capsys.readouterr().out.splitlines()[0]
    assert code == 0
    assert first_line == "building the standard DPD fluid: N = 375 beads"


def _scene_file(tmp_path, types: str) -> str:
    path = tmp_path / "scene.toml"
    path.write_text(f"box = 10\n{types}\n[pairs.default]\na = 25\n")
    return str(path)


def test_run_refuses_a_scene_density_beyond_the_machine(tmp_path, capsys):
    code = main(["run", _scene_file(tmp_path, "[types.W]\ndensity = 1e12\n"), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2
    assert "Traceback" not in err
    assert "types.W.density = 1e+12" in err and "1e+15 beads" in err and "GiB" in err, err


def test_run_prints_the_count_up_front(tmp_path, capsys):
    scene = _scene_file(tmp_path, "[types.W]\ndensity = 3\n[types.B]\ncount = 7\n")
    main(["run", scene, "--steps", "0", "--equilibrate", "0", "--output-dir",
          str(tmp_path / "out"), "--no-progress"])  # fmt: skip
    lines = capsys.readouterr().out.splitlines()
    assert lines[1] == "building N = 3,007 beads (W 3,000, B 7)"


def test_python_builders_raise_value_error(machine_of_24_gib):
    with pytest.raises(ValueError, match=r"standard_fluid\(box = 400.*192,000,000 beads.*GiB"):
        dpd.standard_fluid(box=400)
    with pytest.raises(ValueError, match=r"density = 1e\+09.*1e\+12 beads"):
        dpd.standard_fluid(density=1e9)
    with pytest.raises(ValueError, match=r"n_bodies = 1000000000"):
        dpd.suspension(dpd.sphere(1.0, "W"), n_bodies=10**9)
    with pytest.raises(ValueError, match=r"body 'sphere'.*bead lattice.*GiB"):
        dpd.sphere(1e4, "W")


def test_scene_keys_that_size_the_run_are_named(machine_of_24_gib):
    def scene(**changes) -> Scene:
        fields = dict(box=[10.0], types={"W": TypeSpec(density=3.0)}, pairs={"default": PairSpec()})
        fields.update(changes)
        return Scene(**fields)

    with pytest.raises(ValueError, match=r"types\.W\.count = 100000000000"):
        bead_plan(scene(types={"W": TypeSpec(count=10**11)}))
    from openmm_dpd.scene import BodySpec, PolymerSpec

    with pytest.raises(ValueError, match=r"polymers\[0\]\.count = 1000000000 chains"):
        bead_plan(scene(types={"W": TypeSpec(density=3.0), "P": TypeSpec()},
                        polymers=[PolymerSpec(["P"] * 10, count=10**9)]))  # fmt: skip
    with pytest.raises(ValueError, match=r"bodies\[0\]\.count = 100000000 bodies"):
        bead_plan(scene(bodies=[BodySpec(shape="sphere", type="W", radius=1.0, count=10**8)]))
    # each part fits, together they do not: the message names the largest part
    huge = dict(W=TypeSpec(count=7 * 10**9 // 1000), B=TypeSpec(count=6 * 10**9 // 1000))
    with pytest.raises(ValueError, match=r"the scene \(largest part: types\.W\.count"):
        bead_plan(scene(types=huge, box=[10.0]))


def test_a_density_that_rounds_to_no_bead_is_an_error():
    tiny = Scene(box=[10.0], types={"W": TypeSpec(density=3.0), "B": TypeSpec(density=1e-4)},
                 pairs={"default": PairSpec()})  # fmt: skip
    with pytest.raises(SceneError, match=r"types\.B\.density = 0\.0001 gives 0\.1 beads.*rounds"):
        build(tiny)


def test_a_type_left_without_beads_is_a_warning_on_screen_and_in_the_summary(tmp_path, capsys):
    scene = _scene_file(tmp_path, "[types.W]\ndensity = 3\n[types.B]\ncount = 0\n[types.C]\n")
    summary = tmp_path / "summary.json"
    code = main(["run", scene, "--steps", "0", "--equilibrate", "0", "--summary", str(summary),
                 "--output-dir", str(tmp_path / "out"), "--no-progress"])  # fmt: skip
    err = capsys.readouterr().err
    warnings = json.loads(summary.read_text())["warnings"]
    assert code == 0
    for name, why in (("B", "types.B.count = 0"), ("C", "no count or density")):
        said = [w for w in warnings if f"type {name!r} has no beads" in w]
        assert len(said) == 1 and why in said[0], warnings
        assert err.count(f"type {name!r} has no beads") == 1, err  # said once, up front


def test_estimate_matches_the_documented_rule():
    assert _memory.estimated_bytes(10**6) == _memory.FIXED_BYTES + 2048 * 10**6
    assert _memory.check_bead_count(2999.6, "x", "y") == 3000
    with pytest.raises(ValueError, match="no count"):
        _memory.check_bead_count(float("nan"), "x", "y")


def test_bench_memory_measures_bytes_per_bead(capsys, tmp_path):
    from openmm_dpd.bench import main as bench

    path = tmp_path / "memory.json"
    assert bench(["memory", "--box", "5", "--json", str(path)]) == 0
    out = capsys.readouterr().out
    assert out.startswith("N = 375 (split path): peak ") and "bytes per bead" in out
    assert bench(["memory", "--box", "5", "--fused", "--json", str(path)]) == 0
    assert bench(["memory", "--box", "5", "--json", str(path)]) == 0  # replaces its own row
    rows = json.loads(path.read_text())["rows"]
    assert [(r["path"], r["n_particles"]) for r in rows] == [("fused", 375), ("split", 375)]
