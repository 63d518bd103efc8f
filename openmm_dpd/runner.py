"""Running a scene: equilibration, the production loop with its progress bar, Ctrl-C, and
every output the scene names (trajectory, CSV, g(r), JSON summary, plot).

Files are written as the run goes (the CSV each chunk of steps, the trajectory each frame),
so an interrupted or failed run keeps what it wrote; the summary says how the run ended.
"""

from __future__ import annotations

import json
import math
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .model import create_simulation
from .observables import ObservableReporter, estimate
from .reporters import CSVWriter, RDFCollector, trajectory_reporter, write_topology
from .rigid import FRAME_TYPE
from .scene import BuiltScene, Scene, build

__all__ = ["UNITS", "RunResult", "run_scene"]

# reduced DPD units carry OpenMM's numbers (r_c = 1 nm, m = 1 Da, kT = 1 kJ/mol)
UNITS = {
    "kT": "kJ/mol (reduced energy)",
    "pressure": "kJ/mol/nm^3 (reduced pressure)",
    "stress": "kJ/mol/nm^3 (reduced stress)",
    "body_kT": "kJ/mol (reduced energy)",
}


def _units(name: str) -> str:
    for prefix, unit in UNITS.items():
        if name.startswith(prefix):
            return unit
    raise KeyError(name)


@dataclass
class RunResult:
    """What a run produced: the summary (as written to JSON) and the files it wrote."""

    summary: dict
    files: dict[str, str] = field(default_factory=dict)

    @property
    def interrupted(self) -> bool:
        return bool(self.summary.get("interrupted"))


def _simulation(built: BuiltScene):
    scene, model = built.scene, built.model
    spec = scene.integrator
    if scene.method() == "quaternion":
        from .quaternion import QuaternionSimulation

        return QuaternionSimulation(model, spec.dt, spec.lambda_, spec.platform)
    return create_simulation(
        model,
        dt=spec.dt,
        lambda_=spec.lambda_,
        platform=spec.platform,
        threads=spec.threads,
        record_constraint_forces=built.needs_constraint_forces,
    )


def _progress(total: int, label: str, enabled: bool):
    from tqdm import tqdm

    return tqdm(
        total=total,
        desc=label,
        unit="step",
        disable=not enabled or total == 0,
        file=sys.stderr,
        dynamic_ncols=True,
        leave=True,
    )


class _Interrupt:
    """Ctrl-C as a request, honoured between chunks of steps: a KeyboardInterrupt raised
    inside OpenMM's step (the pair force's Python callback) would not arrive as one."""

    def __init__(self) -> None:
        self.requested = False
        self._previous = None

    def __enter__(self) -> _Interrupt:
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._request)
        return self

    def _request(self, signum, frame) -> None:
        if self.requested:  # a second Ctrl-C: stop at once
            raise KeyboardInterrupt
        self.requested = True

    def __exit__(self, *exc) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)


def _advance(
    simulation,
    steps: int,
    bar,
    recorder: ObservableReporter | None,
    csv,
    interrupt: _Interrupt,
) -> None:
    chunk = max(1, min(100, steps // 100 or 1))
    done = 0
    while done < steps and not interrupt.requested:
        n = min(chunk, steps - done)
        simulation.step(n)
        done += n
        if csv is not None:
            csv.flush_new(recorder)
        if recorder is not None and recorder.samples["kT"]:
            bar.set_postfix(kT=f"{recorder.samples['kT'][-1]:.4f}", refresh=False)
        bar.update(n)


def _observable_summary(recorder: ObservableReporter) -> dict:
    out = {}
    for name, values in recorder.samples.items():
        entry = {"units": _units(name), "n_samples": len(values)}
        if len(values) >= 2:
            e = estimate(values)
            entry.update(mean=e.mean, stderr=e.stderr, inefficiency=e.inefficiency)
        else:
            entry.update(mean=float(values[0]) if values else None, stderr=None)
        out[name] = entry
    return out


def run_scene(
    scene: Scene,
    *,
    steps: int | None = None,
    output_dir: str | Path | None = None,
    summary: str | Path | None = None,
    progress: bool = True,
) -> RunResult:
    """Build and run ``scene``, writing the outputs it names.

    ``steps`` overrides the scene's production steps, ``output_dir`` its output directory,
    ``summary`` its summary file (a path of its own, not inside the directory).  Ctrl-C ends
    the run cleanly: what was written stays, and the summary records ``interrupted``.  An
    error (a run that blows up) also keeps the files and writes the summary with the error
    before it is raised again.
    """
    spec, out = scene.integrator, scene.output
    production = spec.steps if steps is None else int(steps)
    if production < 0:
        raise ValueError(f"steps = {production} must be >= 0")
    directory = Path(out.directory if output_dir is None else output_dir)
    directory.mkdir(parents=True, exist_ok=True)
    files: dict[str, str] = {}

    def place(key: str, name: str) -> Path | None:
        if not name:
            return None
        files[key] = str(directory / name)
        return directory / name

    if summary:
        summary_path = Path(summary)
        files["summary"] = str(summary_path)
    else:
        summary_path = place("summary", out.summary)
    warnings = [
        f"output.{key} = {interval} exceeds the {production} steps: {what} will hold no frame"
        for key, interval, what, wanted in (
            ("trajectory_interval", out.trajectory_interval, "the trajectory", out.trajectory),
            ("rdf_interval", out.rdf_interval, "g(r)", scene.wants("rdf")),
            ("interval", out.interval, "the observables", True),
        )
        if wanted and interval > production
    ]
    built = build(scene)
    model = built.model
    simulation = _simulation(built)
    started = time.perf_counter()
    interrupt = _Interrupt()
    with interrupt, _progress(spec.equilibration, "equilibrate", progress) as bar:
        _advance(simulation, spec.equilibration, bar, None, None, interrupt)
    recorder = ObservableReporter(
        model,
        reportInterval=out.interval,
        pressure=scene.wants("pressure"),
        stress=scene.wants("stress"),
        bodies=scene.wants("bodies"),
    )
    simulation.reporters.append(recorder)
    csv = CSVWriter(place("csv", out.csv), recorder, spec.dt) if out.csv else None
    trajectory = None
    if out.trajectory:
        path = place("trajectory", out.trajectory)
        trajectory = trajectory_reporter(path, out.trajectory_interval)
        simulation.reporters.append(trajectory)
        if path.suffix == ".dcd":  # a DCD holds coordinates only: mdtraj.load needs top=
            write_topology(place("topology", path.stem + ".pdb"), model, simulation)
    rdf = None
    if scene.wants("rdf"):
        rdf = RDFCollector(model, out.rdf_interval, out.rdf_r_max, out.rdf_bins)
        simulation.reporters.append(rdf)
    first = simulation.currentStep
    interrupted, error = False, None
    production_start = time.perf_counter()
    try:
        with interrupt, _progress(production, "run", progress) as bar:
            _advance(simulation, production, bar, recorder, csv, interrupt)
    except KeyboardInterrupt:
        interrupted = True
    except Exception as caught:
        error = caught
    interrupted = interrupted or interrupt.requested
    wall = time.perf_counter() - production_start
    done = simulation.currentStep - first
    if trajectory is not None:
        trajectory.close()
    if csv is not None:
        csv.close(recorder)
    result = {
        "scene": scene.name,
        "method": scene.method(),
        "n_particles": model.n_particles,
        "n_beads": sum(t != FRAME_TYPE for t in model.bead_types),
        "dt": spec.dt,
        "lambda": spec.lambda_,
        "platform": spec.platform,
        "equilibration_steps": spec.equilibration,
        "steps": done,
        "steps_requested": production,
        "interrupted": interrupted,
        "error": None if error is None else f"{type(error).__name__}: {error}",
        "ms_per_step": 1e3 * wall / done if done else None,
        "wall_seconds": wall,
        "wall_seconds_total": time.perf_counter() - started,
        "wall_seconds_per_time_unit": wall / (done * spec.dt) if done else None,
        "observables": _observable_summary(recorder),
        "warnings": warnings,
    }
    if rdf is not None and rdf.frames:
        path = place("rdf", out.rdf_file)
        result["rdf"] = rdf.write(path)
    if out.plot and done:
        from .plots import plot_run

        path = place("plot", out.plot)
        positions = simulation.context.getState(getPositions=True).getPositions(asNumpy=True)._value
        plot_run(path, scene.name, recorder, spec.dt, rdf, model, positions)
    # a file with no frame (interval longer than the run) was never opened; the warnings say so
    files = {k: v for k, v in files.items() if k == "summary" or Path(v).exists()}
    result["files"] = dict(files)
    if summary_path is not None:
        summary_path.parent.mkdir(parents=True, exist_ok=True)
        summary_path.write_text(json.dumps(_finite(result), indent=2))
    if error is not None:
        raise error
    return RunResult(summary=result, files=files)


def _finite(value):
    """JSON has no NaN: non-finite numbers become null."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, np.generic):
        return _finite(value.item())
    return value
