"""What a run writes to disk or keeps for later: the full-precision state record that the
quaternion replay reads, the mdtraj trajectory, the CSV of observables and the JSON summary."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np
import openmm

from .errors import InputError

__all__ = [
    "CSVWriter",
    "RDFCollector",
    "StateRecord",
    "StateRecorder",
    "TrajectoryWriter",
    "VelocityProfile",
    "WallCrossings",
    "WallStress",
    "finite_json",
    "load_state_record",
    "rdf_selections",
    "read_csv_samples",
    "write_profile",
    "write_rdf",
    "write_topology",
]


@dataclass
class StateRecord:
    """Consecutive steps of a run at full precision: steps (K,), positions, velocities and the
    integrator's accelerations a (K, N, 3), with the step length and λ that made them."""

    steps: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    dt: float
    lambda_: float
    boxes: np.ndarray | None = None  # (K, 3, 3) box vectors of each step (a sheared box)

    def save(self, path: str | os.PathLike) -> None:
        """Write an ``.npz`` file that :func:`load_state_record` reads back."""
        extra = {} if self.boxes is None else {"boxes": self.boxes}
        np.savez(
            path,
            steps=self.steps,
            positions=self.positions,
            velocities=self.velocities,
            accelerations=self.accelerations,
            dt=self.dt,
            lambda_=self.lambda_,
            **extra,
        )


def load_state_record(path: str | os.PathLike) -> StateRecord:
    """Read a record written by :meth:`StateRecord.save`."""
    with np.load(path) as data:
        return StateRecord(
            steps=data["steps"],
            positions=data["positions"],
            velocities=data["velocities"],
            accelerations=data["accelerations"],
            dt=float(data["dt"]),
            lambda_=float(data["lambda_"]),
            boxes=data["boxes"] if "boxes" in data else None,
        )


class StateRecorder:
    """An OpenMM reporter that keeps every step's unwrapped positions, velocities and the
    integrator's per-DOF accelerations ``a`` in float64 (a trajectory file's float32 would
    turn into force errors of 2 m δx/Δt² when constraint forces are inferred from it).

    It costs three N × 3 copies per step; meant for replaying a stretch of a run
    (:func:`openmm_dpd.quaternion.replay`), not for long production runs.  In a sheared run
    it also keeps each step's box and undoes the run's wraps (positions by the lattice
    vectors, x-velocities by the remap: each particle continues from where it was the step
    before), so that the record is one continuous trajectory.
    """

    def __init__(self) -> None:
        self._steps: list[int] = []
        self._positions: list[np.ndarray] = []
        self._velocities: list[np.ndarray] = []
        self._accelerations: list[np.ndarray] = []
        self._boxes: list[np.ndarray] = []
        self._integrator = None

    def describeNextReport(self, simulation) -> dict:
        return {"steps": 1, "periodic": False, "include": ["positions", "velocities"]}

    def report(self, simulation, state: openmm.State) -> None:
        self._integrator = simulation.integrator
        self._steps.append(simulation.currentStep)
        positions = state.getPositions(asNumpy=True)._value.copy()
        velocities = state.getVelocities(asNumpy=True)._value.copy()
        box = state.getPeriodicBoxVectors(asNumpy=True)._value.copy()
        shear = getattr(simulation.integrator, "shear", None)
        if shear is not None:
            from ._protocol import SHEAR_RATE_PARAMETER

            positions, velocities = shear.continued(
                self._positions[-1] if self._positions else None,
                positions,
                velocities,
                simulation.context.getParameter(SHEAR_RATE_PARAMETER),
                float(box[1, 0]),
            )
        self._positions.append(positions)
        self._velocities.append(velocities)
        self._boxes.append(box)
        self._accelerations.append(np.array(simulation.integrator.getPerDofVariableByName("a")))

    def record(self) -> StateRecord:
        """What was kept so far."""
        if len(self._steps) < 3:
            raise InputError("a state record needs at least 3 consecutive steps; run longer")
        return StateRecord(
            steps=np.array(self._steps),
            positions=np.array(self._positions),
            velocities=np.array(self._velocities),
            accelerations=np.array(self._accelerations),
            dt=float(self._integrator.getStepSize()._value),
            lambda_=float(self._integrator.getGlobalVariableByName("lambda_")),
            boxes=np.array(self._boxes),
        )


class TrajectoryWriter:
    """An OpenMM reporter that writes unwrapped positions, time and box every ``interval``
    steps through mdtraj's file classes: ``.h5`` (HDF5, with the topology) or ``.dcd``
    (coordinates only: :func:`write_topology` writes the PDB to read it with).

    ``simulation.reporters.append(TrajectoryWriter("run.h5", 100, model))`` and ``close()``
    when done (or use it as a context manager); ``mdtraj.load("run.h5")`` then opens it.
    The file is created at the first frame, so a run shorter than ``interval`` leaves none
    rather than a file mdtraj cannot read.  Positions are the integrator's own (not wrapped
    into the box): a bead keeps its place beside its velocity, and a sheared box's lean is
    in each frame's cell.  Each frame is flushed as it is written.  ``keep`` frames of an
    existing file are carried over (a resumed run keeps the frames up to its checkpoint and
    drops any written after it, so no frame is lost or repeated); mdtraj cannot append, so
    they are rewritten.
    """

    def __init__(
        self, path: str | os.PathLike, interval: int, model, keep: int = 0, top=None
    ) -> None:
        import mdtraj

        self.path = str(path)
        if int(interval) < 1:
            raise InputError(f"trajectory interval = {interval}: must be >= 1")
        self.interval = int(interval)
        self._hdf5 = self.path.endswith(".h5")
        if not (self._hdf5 or self.path.endswith(".dcd")):
            raise InputError(f"trajectory {self.path!r}: use a .h5 or .dcd file")
        self._topology = mdtraj.Topology.from_openmm(model.topology)
        self._scale = 1.0 if self._hdf5 else 10.0  # nm in HDF5, angstrom in DCD
        self._file = None
        self.frames = 0
        if keep:
            kwargs = {} if self._hdf5 else {"top": top}
            previous = mdtraj.load(self.path, **kwargs)[:keep]
            if previous.n_frames < keep:
                raise InputError(
                    f"{self.path} holds {previous.n_frames} frames, the checkpoint expects "
                    f"{keep}: it was changed since; start afresh without --resume"
                )
            for k in range(previous.n_frames):
                self._write(
                    previous.xyz[k],
                    float(previous.time[k]),
                    previous.unitcell_lengths[k],
                    previous.unitcell_angles[k],
                )
        elif os.path.exists(self.path):
            os.remove(self.path)  # a stale file from an earlier run is not this run's

    def _open(self) -> None:
        import mdtraj

        if os.path.exists(self.path):
            os.remove(self.path)
        if self._hdf5:
            self._file = mdtraj.formats.HDF5TrajectoryFile(self.path, "w")
            self._file.topology = self._topology
        else:
            self._file = mdtraj.formats.DCDTrajectoryFile(self.path, "w")

    def describeNextReport(self, simulation) -> dict:
        steps = self.interval - simulation.currentStep % self.interval
        return {"steps": steps, "periodic": False, "include": ["positions"]}

    def _write(self, xyz_nm: np.ndarray, time: float, lengths_nm, angles_deg) -> None:
        if self._file is None:
            self._open()
        xyz = np.asarray(xyz_nm, np.float32)[None] * self._scale
        lengths = np.asarray(lengths_nm, np.float32)[None] * self._scale
        angles = np.asarray(angles_deg, np.float32)[None]
        if self._hdf5:
            self._file.write(
                coordinates=xyz, time=np.array([time]), cell_lengths=lengths, cell_angles=angles
            )
        else:
            self._file.write(xyz, cell_lengths=lengths, cell_angles=angles)
        if self._hdf5:  # the DCD writer issues unbuffered writes and keeps its header
            self._file.flush()  # count current itself; HDF5 buffers until flushed
        self.frames += 1

    def report(self, simulation, state) -> None:
        from mdtraj.utils import box_vectors_to_lengths_and_angles

        a, b, c = state.getPeriodicBoxVectors(asNumpy=True)._value
        *lengths, alpha, beta, gamma = box_vectors_to_lengths_and_angles(a, b, c)
        positions = state.getPositions(asNumpy=True)._value
        self._write(positions, state.getTime()._value, lengths, (alpha, beta, gamma))

    def close(self) -> None:
        """Close the file (if a frame opened it); safe to call twice."""
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> TrajectoryWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_topology(path: str | os.PathLike, model, simulation) -> None:
    """A PDB of the current configuration with the model's topology (chains: beads, each
    polymer, each body), to go with a DCD file: ``mdtraj.load(dcd, top=path)``."""
    from openmm import app

    positions = simulation.context.getState(getPositions=True).getPositions()
    with open(path, "w") as handle:
        app.PDBFile.writeFile(model.topology, positions, handle)


def finite_json(value):
    """``value`` ready for JSON, which has no NaN: non-finite numbers become null, NumPy
    scalars Python numbers."""
    if isinstance(value, dict):
        return {k: finite_json(v) for k, v in value.items()}
    if isinstance(value, list):
        return [finite_json(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, np.generic):
        return finite_json(value.item())
    return value


def read_csv_samples(
    path: str | os.PathLike, rows: int | None = None
) -> tuple[list[int], dict[str, list[float]]]:
    """The sampled steps and every observable column of a CSV that :class:`CSVWriter` (or an
    exported LAMMPS deck) wrote; the first ``rows`` rows only when given."""
    import csv
    import itertools

    with open(path, newline="") as handle:
        reader = csv.DictReader(handle)
        columns = [c for c in reader.fieldnames or [] if c not in ("step", "time")]
        kept = list(itertools.islice(reader, rows))
    steps = [int(row["step"]) for row in kept]
    return steps, {c: [float(row[c]) for row in kept] for c in columns}


class CSVWriter:
    """The observables of an :class:`~openmm_dpd.observables.ObservableReporter` as CSV rows
    (step, time, one column per observable), appended as the run goes."""

    def __init__(self, path: str | os.PathLike, recorder, dt: float) -> None:
        import csv

        self.path = str(path)
        self._handle = open(self.path, "w", newline="")
        self._writer = csv.writer(self._handle)
        self._columns = list(recorder.samples)
        self._writer.writerow(["step", "time", *self._columns])
        self._dt = float(dt)
        self._written = 0
        self.flush_new(recorder)  # rows a resumed run carried over

    def flush_new(self, recorder) -> None:
        """Write the rows sampled since the last call."""
        for k in range(self._written, len(recorder.steps)):
            step = recorder.steps[k]
            values = [recorder.samples[c][k] for c in self._columns]
            self._writer.writerow([step, f"{step * self._dt:.10g}", *[f"{v:.10g}" for v in values]])
        self._written = len(recorder.steps)
        self._handle.flush()

    def close(self, recorder) -> None:
        self.flush_new(recorder)
        self._handle.close()


def rdf_selections(bead_types) -> dict[str, tuple[str | None, str | None]]:
    """The g(r) curves of a run with these beads' types: "all" (None, None), and with two or
    three types every pair "A-B" (A <= B)."""
    import itertools

    kinds = sorted(set(bead_types))
    wanted: dict[str, tuple[str | None, str | None]] = {"all": (None, None)}
    if 1 < len(kinds) <= 3:
        for first, second in itertools.combinations_with_replacement(kinds, 2):
            wanted[f"{first}-{second}"] = (first, second)
    return wanted


class RDFCollector:
    """An OpenMM reporter that keeps the beads' positions every ``interval`` steps and turns
    them into g(r) frame by frame (mdtraj's periodic distances, normalised as its
    ``compute_rdf``): all beads together, and each pair of bead types when there are at most
    three.  Pairs inside one rigid body are left out (they are its lattice, not the liquid's
    structure).  At most 2000 beads of each selection take part (a seeded random subset, the
    same for every frame), which keeps the pair count, not the statistics, bounded.  The
    frames' spread gives the error of g(r)'s mean within the largest pair cutoff
    (:func:`write_rdf`); it cannot see the subset's own sampling error (``docs/lammps.md``
    measures it for a mixed selection)."""

    MAX_ATOMS = 2000

    def __init__(self, model, interval: int, r_max: float, bins: int) -> None:
        import mdtraj

        from .rigid import FRAME_TYPE

        self.interval = int(interval)
        self.r_max = float(r_max)
        self.bins = int(bins)
        self._beads = np.array([i for i, t in enumerate(model.bead_types) if t != FRAME_TYPE])
        self._types = [model.bead_types[i] for i in self._beads]
        self.r_cut = model.params.max_cutoff(set(self._types))
        body_of = np.full(model.n_particles, -1)
        if model.bodies is not None:
            body_of[model.bodies.site_particles] = model.bodies.site_body
        self._body_of = body_of[self._beads]
        self._topology = mdtraj.Topology.from_openmm(model.topology).subset(self._beads)
        self._seed = model.seed
        self._frames: list[np.ndarray] = []
        self._boxes: list[np.ndarray] = []  # each frame's box: a sheared box leans
        self._curves: tuple[int, tuple[np.ndarray, dict]] | None = None

    @property
    def frames(self) -> int:
        return len(self._frames)

    def describeNextReport(self, simulation) -> dict:
        steps = self.interval - simulation.currentStep % self.interval
        return {"steps": steps, "periodic": False, "include": ["positions"]}

    def report(self, simulation, state) -> None:
        positions = state.getPositions(asNumpy=True)._value
        self._frames.append(positions[self._beads].astype(np.float32))
        self._boxes.append(state.getPeriodicBoxVectors(asNumpy=True)._value.astype(np.float32))

    def _selection(self, rng, type_name: str | None) -> np.ndarray:
        names = np.array(self._types)
        chosen = np.arange(len(names)) if type_name is None else np.flatnonzero(names == type_name)
        if len(chosen) > self.MAX_ATOMS:
            chosen = np.sort(rng.choice(chosen, self.MAX_ATOMS, replace=False))
        return chosen

    def frame_curves(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """r and, for "all" and each "A-B", the g(r) of every frame kept so far (F, bins)."""
        if self._curves is None or self._curves[0] != self.frames:
            self._curves = (self.frames, self._compute())
        return self._curves[1]

    def compute(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """{"all": (r, g), "A-B": (r, g), ...}: g(r) averaged over the frames kept so far."""
        r, curves = self.frame_curves()
        return {key: (r, g.mean(axis=0)) for key, g in curves.items()}

    def _compute(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        import mdtraj

        rng = np.random.default_rng(self._seed)
        edges = np.linspace(0.0, self.r_max, self.bins + 1)
        r = 0.5 * (edges[1:] + edges[:-1])
        shell = 4.0 / 3.0 * np.pi * (edges[1:] ** 3 - edges[:-1] ** 3)
        xyz = np.array(self._frames)
        trajectory = mdtraj.Trajectory(xyz, self._topology)
        trajectory.unitcell_vectors = np.array(self._boxes)
        out = {}
        for key, (first, second) in rdf_selections(self._types).items():
            one = self._selection(rng, first)
            if second == first:
                i, j = np.triu_indices(len(one), 1)
                pairs = np.column_stack([one[i], one[j]])
            else:
                two = self._selection(rng, second)
                pairs = np.stack(np.meshgrid(one, two, indexing="ij"), axis=-1).reshape(-1, 2)
            # a body's own beads sit on its lattice: their pairs are structure, not g(r)
            body = self._body_of
            pairs = pairs[(body[pairs[:, 0]] != body[pairs[:, 1]]) | (body[pairs[:, 0]] < 0)]
            # g(r) of each frame, normalised as mdtraj's compute_rdf does (counts over the
            # pairs' ideal-gas share of each shell); distances in chunks of about 2e7
            chunk = max(1, int(2e7 // max(1, len(pairs))))
            curves = []
            for start in range(0, len(trajectory), chunk):
                part = trajectory[start : start + chunk]
                distances = mdtraj.compute_distances(part, pairs, periodic=True)
                for d, volume in zip(distances, part.unitcell_volumes, strict=True):
                    counts = np.histogram(d, bins=edges)[0]
                    curves.append(counts * volume / (len(pairs) * shell))
            out[key] = np.array(curves)
        return r, out

    def write(self, path: str | os.PathLike) -> dict:
        """Write ``r`` and every g(r) as CSV columns; return what the summary says of them."""
        r, curves = self.frame_curves()
        return write_rdf(path, r, curves, self.r_cut)


def write_rdf(
    path: str | os.PathLike, r: np.ndarray, frame_curves: dict[str, np.ndarray], r_cut: float
) -> dict:
    """Write the frame-averaged g(r) of ``frame_curves`` ({"all": (F, bins), "A-B": ...}) as
    CSV columns ``r``, ``g_all``, ``g_A-B``, ...; return the summary's ``rdf`` entry: the
    file, the frame count, each curve's first peak and ``within_cutoff``, the volume-weighted
    mean of g over r < ``r_cut`` (the beads a bead interacts with, relative to an ideal gas)
    per frame, averaged with its standard error (:func:`~openmm_dpd.observables.estimate`).
    One layout for every engine's g(r) (``openmm-dpd run``, ``summarize-lammps``)."""
    from .observables import summary_entry

    means = {key: g.mean(axis=0) for key, g in frame_curves.items()}
    columns = {"r": r, **{f"g_{k}": g for k, g in means.items()}}
    np.savetxt(
        path,
        np.column_stack(list(columns.values())),
        delimiter=",",
        header=",".join(columns),
        comments="",
        fmt="%.8g",
    )
    weight = np.where(r < r_cut, r**2, 0.0)
    units = "dimensionless (mean g(r) for r < r_cut, weighted by r^2)"
    return {
        "file": os.path.basename(path),  # beside the summary, as its "files"
        "frames": len(next(iter(frame_curves.values()))),
        "first_peak": {key: _first_peak(r, g) for key, g in means.items()},
        "r_cut": float(r_cut),
        "within_cutoff": {
            key: summary_entry(g @ weight / weight.sum(), units) for key, g in frame_curves.items()
        },
        "units": "r in nm (reduced length); g dimensionless",
    }


def _first_peak(r: np.ndarray, g: np.ndarray, within: float = 1.5) -> dict | None:
    """The largest g(r) within ``within`` (1.5 cutoffs, the first shell of a DPD liquid),
    or None where g stays at or below 1 there (no peak: e.g. a depleted A-B pair)."""
    near = r <= within
    if not near.any() or g[near].max() <= 1.0:
        return None
    k = int(np.argmax(np.where(near, g, -np.inf)))
    return {"r": float(r[k]), "g": float(g[k])}


class VelocityProfile:
    """An OpenMM reporter that bins the free beads' x-velocities by y every ``interval``
    steps in a sheared run (the flow profile u_x(y), to set against γ̇ (y − L_y/2)) or a
    periodic Poiseuille one (its two parabolas, :mod:`openmm_dpd.body_forces`).

    A bead that has left the box through y is folded back, under shear with its velocity
    remapped (the Lees–Edwards image it stands for); each sample's slope du_x/dy is the
    mass-weighted least-squares slope of its beads' velocities against y, so ``slope()`` is
    an estimate with the correlation time of those samples.  Frames and rigid-body sites are
    left out: the profile is the fluid's.
    """

    def __init__(self, model, interval: int, bins: int) -> None:
        from .rigid import FRAME_TYPE
        from .units import particle_masses

        masses = particle_masses(model.system)
        self._beads = np.array(
            [i for i, t in enumerate(model.bead_types) if t != FRAME_TYPE and masses[i] > 0],
            dtype=np.int64,
        )
        if len(self._beads) < 2:
            raise InputError(
                f"the velocity profile measures the flow of the free beads (the fluid), and "
                f"this model has {len(self._beads)}: add a solvent type to the scene, or "
                "leave 'profile' out of output.observables (the stress and its viscosity "
                "need no free beads)"
            )
        self._masses = masses[self._beads]
        self.interval = int(interval)
        self.bins = int(bins)
        self.length_y = float(model.box_lengths[1])
        self.steps: list[int] = []
        self.slopes: list[float] = []
        self._momentum: list[np.ndarray] = []
        self._mass = np.zeros(self.bins)
        self._count = np.zeros(self.bins)
        self._slab_volume = float(np.prod(model.box_lengths)) / self.bins
        self._sheared = bool(model.shear_rate)  # else no shear parameter: no image remap

    def describeNextReport(self, simulation) -> dict:
        steps = self.interval - simulation.currentStep % self.interval
        return {"steps": steps, "periodic": False, "include": ["positions", "velocities"]}

    def report(self, simulation, state) -> None:
        from ._protocol import SHEAR_RATE_PARAMETER

        rate = simulation.context.getParameter(SHEAR_RATE_PARAMETER) if self._sheared else 0.0
        ly = self.length_y
        y = state.getPositions(asNumpy=True)._value[self._beads, 1]
        vx = state.getVelocities(asNumpy=True)._value[self._beads, 0]
        up = np.floor(y / ly)
        y, vx = y - up * ly, vx - up * rate * ly
        m = self._masses
        y_mean = m @ y / m.sum()
        self.slopes.append(float((m * (y - y_mean)) @ vx / ((m * (y - y_mean)) @ (y - y_mean))))
        slab = np.minimum((y / ly * self.bins).astype(np.int64), self.bins - 1)
        self._momentum.append(np.bincount(slab, m * vx, self.bins))
        self._mass += np.bincount(slab, m, self.bins)
        self._count += np.bincount(slab, None, self.bins)
        self.steps.append(simulation.currentStep)

    def profile(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Slab centres y, mean u_x per slab, and its standard error (correlation time
        counted, from the per-sample slab velocities)."""
        from .observables import estimate

        centres, velocity, _ = self.samples()
        estimates = [estimate(velocity[:, k]) for k in range(self.bins)]
        return (
            centres,
            np.array([e.mean for e in estimates]),
            np.array([e.stderr for e in estimates]),
        )

    def samples(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Slab centres y, each sample's slab velocities u_x (samples, slabs), and the mean
        mass of each slab per sample (what a fit that is linear in u_x needs)."""
        mass_per_sample = self._mass / len(self._momentum)
        centres = (np.arange(self.bins) + 0.5) * self.length_y / self.bins
        # a slab with no free bead (inside a wall) has no flow velocity: NaN, not 0/0
        velocity = np.full((len(self._momentum), self.bins), np.nan)
        np.divide(np.array(self._momentum), mass_per_sample, out=velocity,
                  where=mass_per_sample > 0)  # fmt: skip
        return centres, velocity, mass_per_sample

    def density(self) -> np.ndarray:
        """The mean number density of the free beads in each slab."""
        return self._count / (len(self.steps) * self._slab_volume)

    def write(self, path: str | os.PathLike, rate: float) -> dict:
        """The profile as CSV and what the summary says of it (:func:`write_profile`)."""
        y, u, stderr = self.profile()
        return write_profile(path, y, u, stderr, self.slopes, rate, self.length_y)


class WallStress:
    """An OpenMM reporter of the shear stress the fluid exerts on the walls of a channel or
    Couette cell, τ = (F_x,lower − F_x,upper)/(2 L_x L_z), one sample per ``interval`` steps.

    A wall's force F has two parts: its beads' x-forces in each step's own force evaluation
    (the pair force's, with the conservative force in it on the fused path, else OpenMM's
    conservative force group at the same positions; the walls' beads do not interact with
    one another, so this is the fluid's alone), and the momentum the bounce-backs gave it
    over the interval divided by its length (the kinetic part of the stress, carried across
    the plane by the beads themselves, which no pair force carries).  The pair forces are
    read every step, since their random part is white noise of size σ/√Δt and every step
    counts, and averaged over each interval, so there is one τ per profile sample; the first
    interval only starts the clock and records nothing.
    """

    def __init__(self, model, interval: int) -> None:
        if model.walls is None or model.pair is None:
            raise InputError("the wall stress needs a model with walls (build it with walls=)")
        self.model = model
        self.interval = int(interval)
        self._area = float(model.box_lengths[0] * model.box_lengths[2])
        self._group = None if model.pair.conservative else model.conservative.getForceGroup()
        self.steps: list[int] = []
        self.samples: list[float] = []
        self.kinetic: list[float] = []  # the bounce-backs' part of each sample
        self._last: tuple[int, np.ndarray] | None = None  # step and momentum at the cut
        self._pair: list[float] = []  # F_x,lower − F_x,upper of each step since the cut

    def describeNextReport(self, simulation) -> dict:
        self.model.pair.read_from(simulation.context)  # the forces and momentum are its
        return {"steps": 1, "periodic": False, "include": []}

    def report(self, simulation, state) -> None:
        step = simulation.currentStep
        if self._last is not None:
            forces = np.array(self.model.pair.last_forces)
            if self._group is not None:
                state = simulation.context.getState(getForces=True, groups={self._group})
                forces += state.getForces(asNumpy=True)._value
            walls = self.model.walls
            self._pair.append(float(forces[walls.lower, 0].sum() - forces[walls.upper, 0].sum()))
        if step % self.interval:
            return
        momentum = self.model.pair.wall_momentum()[:, 0]
        last, self._last = self._last, (step, momentum)
        pair, self._pair = self._pair, []
        if last is None or not pair:
            return
        dt = simulation.integrator.getStepSize().value_in_unit(openmm.unit.picosecond)
        bounced = (momentum - last[1]) / ((step - last[0]) * dt)
        kinetic = float(bounced[0] - bounced[1]) / (2.0 * self._area)
        self.samples.append(float(np.mean(pair)) / (2.0 * self._area) + kinetic)
        self.kinetic.append(kinetic)
        self.steps.append(step)


class WallCrossings:
    """An OpenMM reporter that checks every step that no bead (free beads and the rigid
    bodies' beads) lies past a wall's plane: ``crossings`` counts the beads found outside
    the channel, summed over the ``steps`` checked."""

    def __init__(self, model) -> None:
        from .rigid import FRAME_TYPE

        if model.walls is None:
            raise InputError("wall crossings need a model with walls (build it with walls=)")
        walls = set(model.walls.particles.tolist())
        self._beads = np.array(
            [i for i, t in enumerate(model.bead_types) if t != FRAME_TYPE and i not in walls],
            dtype=np.int64,
        )
        self._walls = model.walls
        self._length_y = float(model.box_lengths[1])
        self.crossings = 0
        self.steps = 0

    def describeNextReport(self, simulation) -> dict:
        return {"steps": 1, "periodic": False, "include": ["positions"]}

    def report(self, simulation, state) -> None:
        y = state.getPositions(asNumpy=True)._value[self._beads, 1]
        self.crossings += int(np.count_nonzero(~self._walls.inside(y, self._length_y)))
        self.steps += 1


def write_profile(path, y, u, stderr, slopes, rate: float, length_y: float) -> dict:
    """A flow profile as CSV (y, u_x, stderr, the imposed γ̇ (y − L_y/2)) and the summary's
    ``profile`` entry: the per-sample slopes' mean ± standard error against the rate."""
    from .observables import estimate

    y = np.asarray(y)
    imposed = rate * (y - 0.5 * length_y)
    np.savetxt(path, np.column_stack([y, u, stderr, imposed]), delimiter=",",
               header="y,u_x,u_x_stderr,imposed", comments="", fmt="%.8g")  # fmt: skip
    slope = estimate(slopes)
    return {
        "file": os.path.basename(path),  # beside the summary, as its "files"
        "samples": len(slopes),
        "slope": slope.mean,
        "slope_stderr": slope.stderr,
        "imposed_rate": rate,
        "units": "y in nm, u_x in nm/ps, slope in 1/ps (reduced units)",
    }
