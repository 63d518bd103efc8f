"""Hard cases: the watchdog stops a run that heats up or blows up, early and with a message that
says what happened, at which step and what to try, keeping the last good checkpoint; scene
runs resume from checkpoints exactly (Reference) and after SIGKILL with no frame lost or
repeated; and hard-but-stable cases keep their statistics."""

import csv
import dataclasses
import json
import os
import signal
import subprocess
import sys
import time

import mdtraj
import numpy as np
import pytest

from openmm_dpd.runner import RunStoppedError, run_scene
from openmm_dpd.scene import IntegratorSpec, OutputSpec, PairSpec, Scene, TypeSpec


def _fluid(box=5.0, dt=0.04, lambda_=0.65, a=25.0, gamma=4.5, steps=60, platform="Reference",
           **output):  # fmt: skip
    return Scene(
        name="hard case",
        box=[box],
        types={"W": TypeSpec(density=3.0)},
        pairs={"W-W": PairSpec(a=a, gamma=gamma)},
        seed=11,
        integrator=IntegratorSpec(
            dt=dt, lambda_=lambda_, steps=steps, equilibration=0, platform=platform
        ),
        output=OutputSpec(**{"observables": ["kT"], "interval": 5, **output}),
    )


def _rows(path):
    with open(path) as handle:
        return list(csv.DictReader(handle))


# -- the watchdog ----------------------------------------------------------------------------


def test_runaway_temperature_stops_early_naming_step_and_fix(tmp_path):
    # dt = 0.15 with lambda = 0.5 heats the standard fluid to kT ~ 10 within 100 steps
    scene = _fluid(dt=0.15, lambda_=0.5, steps=400)
    with pytest.raises(RunStoppedError) as stopped:
        run_scene(scene, output_dir=tmp_path, progress=False)
    message = str(stopped.value)
    assert "runaway temperature at step" in message and "smaller dt" in message
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert "runaway temperature" in summary["error"]
    assert summary["steps"] <= 10  # stopped at the first check, not at the end


def test_the_threshold_is_the_users_and_the_last_good_checkpoint_stays(tmp_path):
    # the standard fluid at N = 375 fluctuates by a few percent about kT = 1: a threshold of
    # 1.06 is crossed (deterministically, seeded) some way into the run
    scene = _fluid(dt=0.04, steps=400, checkpoint_interval=5, trajectory="t.h5",
                   trajectory_interval=5)  # fmt: skip
    scene.integrator.max_kT = 1.06
    scene.integrator.equilibration = 100
    with pytest.raises(RunStoppedError, match=r"max_kT = 1\.06") as stopped:
        run_scene(scene, output_dir=tmp_path, progress=False)
    step = json.loads((tmp_path / "checkpoint.json").read_text())["step"]
    assert f"last good checkpoint is step {step}" in str(stopped.value)
    assert 100 < step < 500
    frames = mdtraj.load(tmp_path / "t.h5")  # the trajectory up to the stop is readable
    assert frames.n_frames >= (step - 100) // 5


def test_a_blow_up_is_an_error_with_the_step_not_a_crash(tmp_path):
    # gamma dt / m = 50: the dissipative update overshoots and grows without bound; the run
    # must end with a message, never a crash of the compiled kernel (it once did)
    scene = _fluid(dt=0.1, gamma=500.0, steps=200)
    scene.integrator.max_kT = 1e300  # leave it to the blow-up itself
    with pytest.raises(Exception, match=r"blown up.*smaller dt") as stopped:
        run_scene(scene, output_dir=tmp_path, progress=False)
    assert "at step" in str(stopped.value)
    assert json.loads((tmp_path / "summary.json").read_text())["error"]


# -- checkpoints and resume ------------------------------------------------------------------


def test_resume_continues_the_uninterrupted_run_exactly(tmp_path):
    scene = _fluid(steps=60, checkpoint_interval=20, trajectory="t.h5", trajectory_interval=10)
    whole, parts = tmp_path / "whole", tmp_path / "parts"
    run_scene(scene, output_dir=whole, progress=False)
    run_scene(scene, steps=45, output_dir=parts, progress=False)  # "killed" at 45
    result = run_scene(scene, output_dir=parts, progress=False, resume=True)
    assert result.summary["resumed_from_step"] == 40 and result.summary["steps"] == 60
    assert _rows(whole / "observables.csv") == _rows(parts / "observables.csv")
    first, second = mdtraj.load(whole / "t.h5"), mdtraj.load(parts / "t.h5")
    assert first.n_frames == second.n_frames == 6
    np.testing.assert_array_equal(first.xyz, second.xyz)  # bit for bit on Reference
    np.testing.assert_array_equal(first.time, second.time)


def test_resume_without_a_checkpoint_says_so(tmp_path):
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        run_scene(_fluid(), output_dir=tmp_path, progress=False, resume=True)


def _scene_file(tmp_path, steps):
    text = f"""
name = "killed"
box = 8.0
seed = 5
[types.W]
density = 3.0
[pairs.W-W]
a = 25.0
gamma = 4.5
[integrator]
dt = 0.04
steps = {steps}
platform = "CPU"
[output]
observables = ["kT"]
interval = 5
trajectory = "t.dcd"
trajectory_interval = 10
checkpoint_interval = 50
"""
    path = tmp_path / "killed.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("how", [signal.SIGKILL, signal.SIGINT])
def test_a_killed_run_resumes_with_no_frame_lost_or_repeated(tmp_path, how):
    scene = _scene_file(tmp_path, 100000)
    out = tmp_path / "out"
    process = subprocess.Popen(
        [sys.executable, "-m", "openmm_dpd.cli", "run", str(scene), "--output-dir", str(out),
         "--no-progress"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=dict(os.environ),
    )  # fmt: skip
    sidecar = out / "checkpoint.json"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if sidecar.exists() and json.loads(sidecar.read_text() or "{}").get("step", 0) >= 100:
            break
        time.sleep(0.05)
    time.sleep(0.3)  # kill between checkpoints, with frames written after the last one
    process.send_signal(how)
    process.communicate(timeout=120)
    checkpoint = json.loads(sidecar.read_text())["step"]
    target = checkpoint + 120
    from openmm_dpd.cli import main

    assert main(["run", str(scene), "--output-dir", str(out), "--resume", "--steps",
                 str(target), "--no-progress"]) == 0  # fmt: skip
    frames = mdtraj.load(out / "t.dcd", top=out / "t.pdb")
    assert frames.n_frames == target // 10  # every 10 steps from step 10 to the target
    rows = _rows(out / "observables.csv")
    steps = [int(r["step"]) for r in rows]
    assert steps == list(range(5, target + 1, 5))  # no row lost or repeated
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == target and summary["resumed_from_step"] == checkpoint


# -- hard cases that must stay stable ---------------------------------------------------------


@pytest.mark.parametrize(
    "name, changes",
    [
        ("large dt, lambda 0.65", dict(dt=0.06, lambda_=0.65)),
        ("large dt, lambda 0.5", dict(dt=0.06, lambda_=0.5)),
        ("strong repulsion", dict(a=150.0, dt=0.01)),
        ("high friction", dict(gamma=40.0, dt=0.02)),
    ],
)
def test_hard_but_stable_cases_keep_their_temperature(tmp_path, name, changes):
    scene = _fluid(steps=400, platform="CPU", **changes)
    scene = dataclasses.replace(
        scene, integrator=dataclasses.replace(scene.integrator, equilibration=200)
    )
    kT = run_scene(scene, output_dir=tmp_path, progress=False).summary["observables"]["kT"]
    # the lambda family's own bias at these dt is at most 6 % (science reference §2, λ = 0.5
    # at dt = 0.06: 1.061); 5 standard errors on top
    assert abs(kT["mean"] - 1.0) < 0.065 + 5 * kT["stderr"], name
