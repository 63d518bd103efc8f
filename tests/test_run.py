"""`openmm-dpd run`: the outputs a scene names (mdtraj trajectories, CSV, summary JSON), the
overrides, Ctrl-C, errors, and the quaternion method running through the same outputs."""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import mdtraj
import numpy as np
import pytest

from openmm_dpd.cli import main
from openmm_dpd.model import create_simulation
from openmm_dpd.quaternion import QuaternionSimulation
from openmm_dpd.scene import build, load_scene

SUSPENSION = """\
name = "small suspension"
box = 6.0
seed = 2

[types.W]
density = 3.0

[types.C]

[pairs.default]
a = 25.0
gamma = 4.5

[[bodies]]
shape = "sphere"
radius = 1.0
type = "C"
count = 2
method = "{method}"

[integrator]
dt = 0.02
steps = 1000
equilibration = 5
platform = "{platform}"

[output]
directory = "ignored"
observables = ["kT", "pressure", "stress", "bodies", "rdf"]
interval = 2
trajectory = "{trajectory}"
trajectory_interval = 5
rdf_interval = 5
plot = "run.png"
"""


def _scene(tmp_path, method="rattle", trajectory="traj.h5", platform="Reference") -> Path:
    path = tmp_path / f"{method}.toml"
    path.write_text(SUSPENSION.format(method=method, trajectory=trajectory, platform=platform))
    return path


@pytest.mark.parametrize("trajectory", ["traj.h5", "traj.dcd"])
def test_run_writes_what_the_scene_names(tmp_path, trajectory):
    scene = _scene(tmp_path, trajectory=trajectory)
    out = tmp_path / "out"
    summary_file = tmp_path / "elsewhere" / "summary.json"
    code = main(
        ["run", str(scene), "--steps", "20", "--output-dir", str(out), "--summary",
         str(summary_file), "--no-progress"]
    )  # fmt: skip
    assert code == 0
    summary = json.loads(summary_file.read_text())
    n = summary["n_particles"]
    for name in ("kT", "pressure", "stress_xy", "body_kT_translational", "body_kT_rotational"):
        entry = summary["observables"][name]
        assert set(entry) >= {"mean", "stderr", "units"}
        # every 2nd of steps 6-25 but step 6: its constraint stress needs step 5's state
        assert entry["n_samples"] == 9
    assert 0.5 < summary["observables"]["kT"]["mean"] < 2.0
    assert 10 < summary["observables"]["pressure"]["mean"] < 40
    assert summary["ms_per_step"] > 0 and summary["wall_seconds_per_time_unit"] > 0
    assert summary["steps"] == 20 and not summary["interrupted"]
    # the summary names its files relative to --output-dir (an absolute one here), so that
    # it still holds when the folder moves or the summary is shipped
    assert summary["files"]["csv"] == "observables.csv"
    assert summary["files"]["summary"] == str(Path("..") / "elsewhere" / "summary.json")
    # every file lands in --output-dir, the summary where --summary says
    assert not Path("ignored").exists()
    assert sorted(p.name for p in out.iterdir()) >= sorted(
        ["observables.csv", "rdf.csv", "run.png", trajectory]
    )
    if trajectory.endswith(".dcd"):
        loaded = mdtraj.load(out / trajectory, top=out / "traj.pdb")
    else:
        loaded = mdtraj.load(out / trajectory)
    assert loaded.n_frames == 4 and loaded.n_atoms == n  # steps 10, 15, 20, 25 after 5
    np.testing.assert_allclose(loaded.unitcell_lengths, 6.0, rtol=1e-6)
    bodies = loaded.topology.select("resname BDY")  # the bodies can be selected
    assert len({loaded.topology.atom(i).residue.index for i in bodies}) == 2
    assert sum(loaded.topology.atom(i).name == "FRM" for i in bodies) == 2 * 4
    with open(out / "observables.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 9 and rows[0]["step"] == "8"
    assert float(rows[-1]["time"]) == pytest.approx(24 * 0.02)


def test_quaternion_scene_follows_the_rattle_scene(tmp_path):
    # same state, same noise: the two routes stay within their one-step gaps over a few steps
    rattle_model = build(load_scene(_scene(tmp_path, "rattle"))).model
    quaternion_model = build(load_scene(_scene(tmp_path, "quaternion"))).model
    rattle = create_simulation(rattle_model, dt=0.02, platform="Reference")
    quaternion = QuaternionSimulation(quaternion_model, 0.02, 0.65, platform="Reference")
    rattle.step(5)
    quaternion.step(5)
    x_rattle = rattle.context.getState(getPositions=True).getPositions(asNumpy=True)._value
    sites = rattle_model.bodies.site_particles
    gap = np.abs(quaternion.route.positions[sites] - x_rattle[sites]).max()
    assert 0 < gap < 1e-5  # measured 4.4e-7 (about 1e-7 per step at dt = 0.02)


def test_quaternion_scene_runs_through_the_same_outputs(tmp_path):
    out = tmp_path / "q"
    code = main(
        ["run", str(_scene(tmp_path, "quaternion")), "--steps", "10", "--output-dir", str(out),
         "--no-progress"]
    )  # fmt: skip
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["method"] == "quaternion"
    assert 10 < summary["observables"]["pressure"]["mean"] < 40
    assert mdtraj.load(out / "traj.h5").n_frames == 2


def test_run_help_shows_every_option(capsys):
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    text = capsys.readouterr().out
    for option in ("--steps", "--output-dir", "--summary", "--equilibrate", "--platform",
                   "--no-progress"):  # fmt: skip
        assert option in text


def test_bad_scene_exits_non_zero_naming_the_problem(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(SUSPENSION.replace('shape = "sphere"', 'shape = "cube"'))
    assert main(["run", str(bad), "--no-progress"]) == 2
    assert "cube" in capsys.readouterr().err
    assert main(["run", str(tmp_path / "none.toml")]) == 2


def test_ctrl_c_stops_cleanly_and_keeps_what_was_written(tmp_path):
    scene = _scene(tmp_path, platform="CPU")
    out = tmp_path / "interrupted"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    process = subprocess.Popen(
        [sys.executable, "-m", "openmm_dpd.cli", "run", str(scene), "--steps", "100000",
         "--output-dir", str(out), "--no-progress"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env,
    )  # fmt: skip
    csv_file = out / "observables.csv"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if csv_file.exists() and len(csv_file.read_text().splitlines()) > 20:
            break
        time.sleep(0.2)
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 130, err.decode()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] and 0 < summary["steps"] < 100000
    frames = mdtraj.load(out / "traj.h5")
    assert frames.n_frames >= 2
    # the trajectory is continuous: frames every 5 steps, none lost or repeated
    times = frames.time
    np.testing.assert_allclose(np.diff(times), 5 * 0.02, atol=1e-5)  # float32 times


def test_the_readme_main_job_runs_the_built_in_scene(tmp_path):
    # `openmm-dpd run` without SCENE: the standard fluid (cut short here)
    out = tmp_path / "fluid"
    code = main(["run", "--steps", "20", "--equilibrate", "5", "--output-dir", str(out),
                 "--no-progress"])  # fmt: skip
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scene"] == "standard GW fluid" and summary["n_particles"] == 3000
    assert {"kT", "pressure"} <= set(summary["observables"])
    assert (out / "standard_fluid.png").stat().st_size > 10_000
