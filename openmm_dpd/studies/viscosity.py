"""Rheology: the shear viscosity of a fluid or a suspension, by Lees–Edwards shear and from
equilibrium, and the relative viscosity of suspensions against the classical curves.

* **From shear** (:func:`shear_viscosity`): for each rate γ̇ the scene runs sheared through
  ``openmm-dpd run``'s own runner, and η(γ̇) = ⟨σ_xy⟩/γ̇ ± its standard error (pymbar's
  statistical inefficiency).  This package's σ is tension-positive (reference §4), so this is
  the −⟨P_xy⟩/γ̇ of the pressure tensor P = −σ that LAMMPS reports.  Each row also gives the
  measured flow profile's slope against γ̇ and the peculiar kT.
* **From equilibrium** (:func:`einstein_helfand`): η = V/(2kT) d/dt ⟨(∫₀ᵗ σ_αβ dt')²⟩ from an
  unsheared run, on the time-integrated stress of every step — its random impulse included,
  which a Green–Kubo integral of sampled instantaneous stresses would misjudge (the random
  stress is white noise ∝ Δt^(−1/2), the dissipative one has a δ-correlated part).  The slope
  is taken between two lags past the stress relaxation, averaged over the three off-diagonal
  components; its standard error is the spread of independent blocks of the run.
* **Periodic Poiseuille** (:func:`periodic_poiseuille_viscosity`): the field of Backer et
  al. (2005), +g x̂ per bead in the lower half of the box in y and −g x̂ in the upper,
  drives two opposite Poiseuille flows without walls; η from the curvature of the two
  parabolas of the measured profile (:func:`openmm_dpd.body_forces.periodic_poiseuille_fit`).
* **Channel** (:func:`channel_viscosity`): the fluid between two walls at rest
  (:mod:`openmm_dpd.walls`), pushed along x by g per bead; η and the slip length from the
  parabola of the measured profile (:func:`openmm_dpd.walls.channel_poiseuille_fit`).
* **By method** (:func:`viscosity_methods`): one table of η ± stderr by Lees–Edwards (the
  weighted mean over the rates), Einstein–Helfand, periodic Poiseuille and channel flow for
  one fluid, one Δt.
* **Suspensions** (:func:`suspension_series`): η_r = η_suspension/η_fluid for spheres at
  several volume fractions at one rate, with the constraint part's share of σ_xy, against
  Einstein (1 + 2.5φ), Batchelor (1 + 2.5φ + 6.2φ²) and Krieger–Dougherty
  ((1 − φ/φ_m)^(−2.5 φ_m), φ_m = 0.63), with φ from the hydrodynamic radius that
  :func:`hydrodynamic_radius` measures (the rotational drag of one sphere).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import openmm
from tqdm import tqdm

from .. import _native
from ..errors import InputError
from ..model import create_simulation
from ..observables import STRESS_PARTS, estimate
from ..runner import RunResult, run_scene
from ..scene import (
    BodySpec,
    ForceSpec,
    OutputSpec,
    PairSpec,
    Scene,
    ShearSpec,
    TypeSpec,
    WallsSpec,
    build,
    standard_fluid_scene,
)
from ..units import particle_masses

__all__ = [
    "DEFAULT_RATES",
    "METHODS",
    "batchelor",
    "channel_viscosity",
    "default_fluid_scene",
    "einstein",
    "einstein_helfand",
    "equilibrium_viscosity",
    "hasimoto",
    "hydrodynamic_radius",
    "krieger_dougherty",
    "periodic_poiseuille_viscosity",
    "sedimentation_radius",
    "shear_viscosity",
    "suspension_series",
    "suspension_study",
    "viscosity_methods",
    "viscosity_study",
    "with_hydrodynamic_radius",
]

DEFAULT_RATES = (0.05, 0.1, 0.2)
# the methods of viscosity_methods; "all" means every one
METHODS = ("lees-edwards", "einstein-helfand", "periodic-poiseuille", "channel", "all")
AVAILABLE_METHODS = ("lees-edwards", "einstein-helfand", "periodic-poiseuille", "channel")
# the channel's force per bead: a peak speed of ~0.9 and a wall shear rate of ~0.35 in the
# standard fluid between walls 10 apart, inside the rates Lees–Edwards measures
CHANNEL_G = 0.02
CHANNEL_WALL = 1.0  # each wall's thickness (one cutoff)
PROFILE_BIN = 0.5  # the channel profile's slab width
# the periodic Poiseuille field's force per bead: g r_c/kT = 0.05, in Backer et al.'s range
POISEUILLE_G = 0.05
# lags (time units) between which the Einstein–Helfand slope is taken: past the stress
# relaxation of the DPD fluid (measured: η(τ) flat to 1 % from τ ≈ 1), short against a block
EH_LAGS = (1.0, 4.0)
EH_BLOCKS = 16
PHI_MAX = 0.63  # random close packing, Krieger–Dougherty's φ_m
INTRINSIC = 2.5  # Einstein's [η] for spheres


def einstein(phi):
    """η_r = 1 + 2.5 φ (dilute spheres)."""
    return 1.0 + INTRINSIC * np.asarray(phi, dtype=float)


def batchelor(phi):
    """η_r = 1 + 2.5 φ + 6.2 φ² (Brownian spheres, to φ ≈ 0.1–0.15)."""
    phi = np.asarray(phi, dtype=float)
    return 1.0 + INTRINSIC * phi + 6.2 * phi**2


def krieger_dougherty(phi, phi_max: float = PHI_MAX):
    """η_r = (1 − φ/φ_m)^(−[η] φ_m)."""
    return (1.0 - np.asarray(phi, dtype=float) / phi_max) ** (-INTRINSIC * phi_max)


def default_fluid_scene(box: float = 10.0) -> Scene:
    """The built-in scene: Groot & Warren's standard fluid (box 10, Δt = 0.04, λ = 0.65) on
    the fused pair path."""
    scene = standard_fluid_scene()
    integrator = dataclasses.replace(scene.integrator, fused_pairs=True)
    return dataclasses.replace(scene, box=[box], integrator=integrator)


def _measuring(
    scene: Scene,
    rate: float,
    steps: int,
    equilibration: int,
    interval: int,
    directory: Path,
    observables: list[str] | None = None,
    csv: bool = True,
) -> Scene:
    """``scene`` sheared at ``rate`` (none at 0), recording what a viscosity from shear
    needs (or the ``observables`` given); ``csv`` False writes no CSV of the samples."""
    if observables is None:
        observables = ["kT", "stress", "stress_parts"] + (["profile"] if rate else [])
        if any(body.count for body in scene.bodies):
            observables.append("bodies")
    output = OutputSpec(
        directory=str(directory),
        observables=observables,
        interval=interval,
        csv=OutputSpec.csv if csv else "",
        profile_bins=scene.output.profile_bins,
    )
    integrator = dataclasses.replace(scene.integrator, steps=steps, equilibration=equilibration)
    return dataclasses.replace(
        scene, shear=ShearSpec(rate=rate) if rate else None, integrator=integrator, output=output
    )


def _steps_for(rate: float, rates: Sequence[float], steps: int) -> int:
    """Production steps of one rate: ``steps`` at the highest, (r_max/r)² as many below it,
    so that σ_xy/γ̇ has about the same relative error at every rate."""
    return round(steps * (max(abs(r) for r in rates) / abs(rate)) ** 2)


def _row(rate: float, result: RunResult) -> dict:
    summary, samples = result.summary, result.samples
    shear = summary["shear"]
    profile = shear.get("profile", {})
    row = {
        "rate": rate,
        "eta": shear["eta"],
        "eta_stderr": shear["eta_stderr"],
        "kT": summary["observables"]["kT"]["mean"],
        "kT_stderr": summary["observables"]["kT"]["stderr"],
        "profile_slope": profile.get("slope"),
        "profile_slope_stderr": profile.get("slope_stderr"),
        "ms_per_step": summary["ms_per_step"],
        "steps": summary["steps"],
        "strain": shear["strain"],
    }
    total = float(np.mean(samples["stress_xy"]))
    row["stress_xy_share"] = {
        part: float(np.mean(samples[f"stress_xy_{part}"]) / total) for part in STRESS_PARTS
    }
    if "body_kT_translational" in samples:
        for name in ("body_kT_translational", "body_kT_rotational"):
            e = estimate(samples[name])
            row[name], row[f"{name}_stderr"] = e.mean, e.stderr
    return row


def shear_viscosity(
    scene: Scene,
    rates: Sequence[float] = DEFAULT_RATES,
    steps: int = 2500,
    equilibration: int = 1000,
    interval: int = 5,
    output_dir: str | Path = "viscosity",
    progress: bool = True,
) -> tuple[list[dict], dict[float, dict]]:
    """η(γ̇) ± stderr at each rate, with the flow profile, peculiar kT and σ_xy by part.

    Returns the rows and, per rate, the profile (``y``, ``u``, ``u_stderr``) for plotting.
    ``steps`` are the production steps at the highest rate (see :func:`_steps_for`).
    """
    for rate in rates:
        if not math.isfinite(rate):
            raise InputError(f"shear rate = {rate}: must be a finite number (1/time)")
        if not rate:
            raise InputError("--rates: a rate of 0 has no viscosity from shear; use --equilibrium")
    rows, profiles = [], {}
    for rate in rates:
        directory = Path(output_dir) / f"rate_{rate:g}"
        sheared = _measuring(
            scene, rate, _steps_for(rate, rates, steps), equilibration, interval, directory
        )
        result = run_scene(sheared, progress=progress)
        rows.append(_row(rate, result))
        profile = np.loadtxt(result.files["profile"], delimiter=",", skiprows=1)
        profiles[rate] = {"y": profile[:, 0], "u": profile[:, 1], "u_stderr": profile[:, 2]}
    return rows, profiles


def einstein_helfand(
    stresses: np.ndarray,
    dt: float,
    volume: float,
    kT: float,
    lags: tuple[float, float] = EH_LAGS,
    blocks: int = EH_BLOCKS,
) -> dict:
    """η from stresses sampled every step, (components, steps): each component's integral
    G(t) = Δt Σ σ, the slope of ⟨(G(t + τ) − G(t))²⟩ between the ``lags`` times V/(2kT),
    averaged over the components; the standard error from ``blocks`` independent stretches
    of the run.  No mean is taken off: an off-diagonal stress averages to zero at equilibrium
    by symmetry, and a block's own mean, taken off, would bias the slope low by about
    (τ₁ + τ₂)/T_block."""
    stresses = np.atleast_2d(np.asarray(stresses, dtype=float))
    first, second = (round(lag / dt) for lag in lags)
    length = stresses.shape[1] // blocks
    if length < 5 * second:
        raise InputError(
            f"an Einstein–Helfand estimate needs blocks of at least 5 x {lags[1]:g} time "
            f"units: {stresses.shape[1]} steps of dt = {dt:g} make {blocks} blocks of "
            f"{length * dt:.3g}; run longer"
        )

    def slope(block: np.ndarray) -> float:
        g = np.cumsum(block, axis=1) * dt
        msd = [np.mean((g[:, lag:] - g[:, :-lag]) ** 2, axis=1) for lag in (first, second)]
        return float(np.mean((msd[1] - msd[0]) / ((second - first) * dt)) * volume / (2 * kT))

    etas = np.array([slope(stresses[:, k * length : (k + 1) * length]) for k in range(blocks)])
    return {
        "eta": float(etas.mean()),
        "eta_stderr": float(etas.std(ddof=1) / math.sqrt(blocks)),
        "method": "Einstein-Helfand",
        "lags": list(lags),
        "blocks": blocks,
        "components": stresses.shape[0],
    }


def equilibrium_viscosity(
    scene: Scene,
    steps: int = 20000,
    equilibration: int = 1000,
    output_dir: str | Path = "viscosity",
    progress: bool = True,
) -> dict:
    """η of the unsheared scene by :func:`einstein_helfand` on the stress of every step."""
    directory = Path(output_dir) / "equilibrium"
    # every step's stress: kept in memory for the estimate, not written as a CSV
    unsheared = _measuring(
        scene, 0.0, steps, equilibration, 1, directory, ["kT", "stress"], csv=False
    )
    result = run_scene(unsheared, progress=progress)
    stresses = np.array([result.samples[f"stress_{c}"] for c in ("xy", "xz", "yz")])
    volume = float(np.prod(scene.box_lengths))
    out = einstein_helfand(stresses, scene.integrator.dt, volume, scene.kT)
    out.update(
        kT=result.summary["observables"]["kT"]["mean"],
        steps=result.summary["steps"],
        ms_per_step=result.summary["ms_per_step"],
    )
    return out


def periodic_poiseuille_viscosity(
    scene: Scene,
    g: float = POISEUILLE_G,
    steps: int = 40000,
    equilibration: int = 2000,
    interval: int = 10,
    output_dir: str | Path = "viscosity",
    progress: bool = True,
) -> dict:
    """η of ``scene`` (unsheared) under the periodic Poiseuille field ±g, from its profile
    sampled every ``interval`` steps (the run's ``poiseuille`` summary, see
    :mod:`openmm_dpd.body_forces`), with the steps and time it took.  A periodic Poiseuille
    force of the scene is replaced by this one; its other body forces stay.  Writes the
    profile with its fit as ``periodic_poiseuille/periodic_poiseuille.png``."""
    from ..plots import plot_poiseuille

    if scene.shear is not None:
        raise InputError("the periodic Poiseuille viscosity is measured at rest: remove [shear]")
    forces = [f for f in scene.forces if f.kind != "periodic-poiseuille"]
    pushed = dataclasses.replace(
        scene, forces=[*forces, ForceSpec(kind="periodic-poiseuille", g=float(g))]
    )
    directory = Path(output_dir) / "periodic_poiseuille"
    measuring = _measuring(
        pushed, 0.0, steps, equilibration, interval, directory, ["kT", "profile"]
    )
    result = run_scene(measuring, progress=progress)
    out = dict(result.summary["poiseuille"])
    picture = directory / "periodic_poiseuille.png"
    label = f"{scene.name}: periodic Poiseuille g = {g:g}, dt = {scene.integrator.dt:g}"
    profile = np.loadtxt(result.files["profile"], delimiter=",", skiprows=1)
    plot_poiseuille(picture, label, profile, out["eta"], out["eta_stderr"])
    out.update(
        steps=result.summary["steps"],
        equilibration=equilibration,
        interval=interval,
        profile_bins=measuring.output.profile_bins,
        ms_per_step=result.summary["ms_per_step"],
        file=str(Path("periodic_poiseuille") / out["file"]),  # relative to output_dir
        picture=str(Path("periodic_poiseuille") / picture.name),
    )
    return out


def _channel_scene(scene: Scene, g: float) -> Scene:
    """``scene``'s fluid (one bead type, cubic box L) between two walls at rest, L apart: the
    box L × (L + 2t) × L, the walls of a type "Wl" that meets the fluid as the fluid meets
    itself, a force g along x on every fluid bead."""
    if len(scene.types) != 1 or scene.bodies or scene.polymers:
        raise InputError(
            "the channel viscosity takes a fluid of one bead type (no bodies or polymers); "
            "give such a scene, or use lees-edwards for mixtures and suspensions"
        )
    if scene.shear is not None or scene.forces:
        raise InputError("the channel viscosity is measured at rest with its own force: "
                         "remove [shear] and [[forces]]")  # fmt: skip
    (fluid,) = scene.types
    pair = scene._pair(fluid, fluid)
    length = float(scene.box_lengths[0])
    box = [length, length + 2 * CHANNEL_WALL, length]
    types = {fluid: scene.types[fluid], "Wl": TypeSpec(mass=scene.types[fluid].mass)}
    pairs = {"default": PairSpec(a=pair.a, gamma=pair.gamma, r_cut=pair.r_cut)}
    density = scene.types[fluid].density or 3.0
    # walls refuse bulk observables (pressure, rdf): the channel records what its fit needs
    output = dataclasses.replace(
        scene.output, observables=["kT", "profile"], profile_bins=round(box[1] / PROFILE_BIN)
    )
    return dataclasses.replace(
        scene, name=f"{scene.name} in a channel", box=box, types=types, pairs=pairs,
        walls=WallsSpec(type="Wl", thickness=CHANNEL_WALL, density=density),
        forces=[ForceSpec(kind="constant", force=[float(g), 0.0, 0.0], types=[fluid])],
        output=output,
    )  # fmt: skip


def channel_viscosity(
    scene: Scene,
    g: float = CHANNEL_G,
    steps: int = 40000,
    equilibration: int = 2000,
    interval: int = 10,
    output_dir: str | Path = "viscosity",
    progress: bool = True,
) -> dict:
    """η and the slip length of ``scene``'s fluid from Poiseuille flow in a channel
    (:func:`_channel_scene`: walls at rest, L apart, g per bead along x), from its profile
    sampled every ``interval`` steps (the run's ``walls`` summary); the fit over every bin
    between the walls, and again without those within one cutoff of a wall.  Writes the
    profile and the density profile as ``channel/channel.png``."""
    from ..plots import plot_walls

    directory = Path(output_dir) / "channel"
    measuring = _measuring(
        _channel_scene(scene, g), 0.0, steps, equilibration, interval, directory,
        ["kT", "profile"],
    )  # fmt: skip
    result = run_scene(measuring, progress=progress)
    walls = result.summary["walls"]
    out = dict(walls["channel"])
    kept = ("eta", "eta_stderr", "slip_length", "slip_length_stderr", "exclude")
    out["bulk"] = {k: walls["channel_bulk"][k] for k in kept}
    picture = directory / "channel.png"
    label = (
        f"parabola: η = {out['eta']:.3f} ± {out['eta_stderr']:.3f}, slip {out['slip_length']:.2f}"
    )
    profile = np.loadtxt(result.files["profile"], delimiter=",", skiprows=1)
    title = f"{scene.name} in a channel: g = {g:g}, dt = {scene.integrator.dt:g}"
    plot_walls(picture, title, profile, walls["planes"], label)
    out.update(
        steps=result.summary["steps"],
        equilibration=equilibration,
        interval=interval,
        profile_bins=measuring.output.profile_bins,
        box=list(measuring.box),
        crossings=walls["crossings"],
        steps_checked=walls["steps_checked"],
        density_profile_range=[
            float(np.min(profile[profile[:, 3] > 0, 3])),
            float(np.max(profile[:, 3])),
        ],
        ms_per_step=result.summary["ms_per_step"],
        file=str(Path("channel") / walls["file"]),  # relative to output_dir
        picture=str(Path("channel") / picture.name),
    )
    return out


def _weighted_mean(rows: Sequence[dict]) -> tuple[float, float]:
    weights = np.array([1.0 / r["eta_stderr"] ** 2 for r in rows])
    etas = np.array([r["eta"] for r in rows])
    return float(weights @ etas / weights.sum()), float(1.0 / math.sqrt(weights.sum()))


def viscosity_methods(
    scene: Scene | None = None,
    methods: Sequence[str] = ("all",),
    rates: Sequence[float] = DEFAULT_RATES,
    steps: int = 2500,
    equilibration: int = 1000,
    equilibrium_steps: int = 20000,
    g: float = POISEUILLE_G,
    poiseuille_steps: int = 40000,
    output_dir: str | Path = "viscosity",
    progress: bool = True,
    channel_g: float = CHANNEL_G,
) -> dict:
    """What ``openmm-dpd viscosity --method`` does: η ± stderr of one scene at one Δt by each
    method of ``methods`` (:data:`METHODS`): "lees-edwards" (the inverse-variance weighted
    mean of :func:`shear_viscosity` over ``rates``, each rate's row kept), "einstein-helfand"
    (:func:`equilibrium_viscosity`), "periodic-poiseuille"
    (:func:`periodic_poiseuille_viscosity`), "channel" (:func:`channel_viscosity`, at
    ``channel_g`` for ``poiseuille_steps``); "all": those four (without the native plugin,
    which walls need, the first three).  Each row after the first says how many combined
    standard errors it lies from the first."""
    wanted = list(methods)
    for method in wanted:
        if method not in METHODS:
            raise InputError(f"--method {method!r}: use one of {', '.join(METHODS)}")
    if "all" in wanted:
        # walls act in the native plugin only: a machine without it runs the other three
        native = _native.default_route() == "native"
        wanted = [m for m in AVAILABLE_METHODS if native or m != "channel"]
    scene = default_fluid_scene() if scene is None else scene
    directory = Path(output_dir)
    directory.mkdir(parents=True, exist_ok=True)
    rows = []
    for method in dict.fromkeys(wanted):
        if method == "lees-edwards":
            by_rate, _ = shear_viscosity(
                scene, rates, steps, equilibration, output_dir=directory, progress=progress
            )
            eta, stderr = _weighted_mean(by_rate)
            how = "<sigma_xy>/rate at each rate, inverse-variance weighted mean"
            row = {"eta": eta, "eta_stderr": stderr, "rates": by_rate, "how": how}
        elif method == "einstein-helfand":
            row = equilibrium_viscosity(
                scene, equilibrium_steps, equilibration, directory, progress
            )
            row["how"] = row.pop("method")
        elif method == "channel":
            row = channel_viscosity(
                scene, channel_g, poiseuille_steps, equilibration, output_dir=directory,
                progress=progress,
            )  # fmt: skip
            row["how"] = row.pop("method")
        else:
            row = periodic_poiseuille_viscosity(
                scene, g, poiseuille_steps, equilibration, output_dir=directory, progress=progress
            )
            row["how"] = row.pop("method")
        rows.append({"method": method, **row})
    first = rows[0]
    for row in rows[1:]:
        combined = math.hypot(row["eta_stderr"], first["eta_stderr"])
        row[f"sigmas_from_{first['method']}"] = (row["eta"] - first["eta"]) / combined
    return {
        "scene": scene.name,
        "dt": scene.integrator.dt,
        "lambda": scene.integrator.lambda_,
        "box": [float(x) for x in scene.box_lengths],
        "methods": rows,
    }


def _suspension_scene(
    fluid: Scene, radius: float, count: int, box: float, seed: int, body_type: str = "C"
) -> Scene:
    """``count`` spheres of bead radius ``radius`` in the fluid of ``fluid`` (one bead type),
    their beads interacting like the solvent's."""
    (solvent,) = fluid.types
    pair = fluid._pair(solvent, solvent)
    return dataclasses.replace(
        fluid,
        name=f"{count} spheres of R = {radius:g} in a box of {box:g}",
        box=[box],
        seed=seed,
        types={solvent: fluid.types[solvent], body_type: TypeSpec(mass=fluid.types[solvent].mass)},
        pairs={"default": PairSpec(a=pair.a, gamma=pair.gamma, r_cut=pair.r_cut)},
        bodies=[BodySpec(shape="sphere", type=body_type, radius=radius, count=count)]
        if count
        else [],
    )


class _Torque:
    """A PythonForce callable: a torque ``torque`` ẑ on one rigid body, as the forces
    F_k = m_k α × d_k on its frame (α = I⁻¹ τ), which add up to no force and exactly τ."""

    def __init__(self, frame: np.ndarray, masses: np.ndarray, torque: float) -> None:
        self.frame, self.masses, self.torque = frame, masses, np.array([0.0, 0.0, torque])

    def __call__(self, state: openmm.State):
        x = state.getPositions(asNumpy=True)._value
        m = self.masses[:, None]
        d = x[self.frame] - (m * x[self.frame]).sum(axis=0) / m.sum()
        second = np.einsum("k,ki,kj->ij", self.masses, d, d)
        inertia = np.trace(second) * np.eye(3) - second
        alpha = np.linalg.solve(inertia, self.torque)
        forces = np.zeros_like(x)
        forces[self.frame] = m * np.cross(alpha, d)
        return 0.0, forces


def _sphere_series(model, scene: Scene, platform: str, steps: int, equilibration: int,
                   desc: str, progress: bool, sample) -> list[float]:  # fmt: skip
    """Run ``model`` with ``scene``'s integrator: ``equilibration`` steps, then every 10 of
    ``steps`` one ``sample(kinetics of the bodies, velocities)``."""
    spec = scene.integrator
    simulation = create_simulation(model, dt=spec.dt, lambda_=spec.lambda_, platform=platform)
    simulation.step(equilibration)
    series = []
    with tqdm(total=steps, desc=desc, disable=not progress) as bar:
        for _ in range(steps // 10):
            simulation.step(10)
            state = simulation.context.getState(getPositions=True, getVelocities=True)
            v = state.getVelocities(asNumpy=True)._value
            x = state.getPositions(asNumpy=True)._value
            series.append(sample(model.bodies.kinematics(x, v, model.box_lengths), v))
            bar.update(10)
    return series


def hydrodynamic_radius(
    fluid: Scene,
    radius: float,
    box: float,
    eta: float,
    torque: float | None = None,
    steps: int = 20000,
    equilibration: int = 1000,
    platform: str = "CPU",
    progress: bool = True,
) -> dict:
    """The hydrodynamic radius of one bead sphere from its rotational drag.

    A constant torque τ ẑ turns the sphere in the fluid at rest; its mean angular velocity
    Ω about z gives the rotational drag ζ_r = τ/Ω = 8πη R_h³ with the fluid's measured η.
    The rotational drag is chosen over the translational one because its error is smaller
    for the same run: ⟨Ω⟩ has the fluctuation–dissipation error sqrt(2kT/(ζ_r T)), and R_h
    goes as its cube root; the periodic images' correction is of order (R/L)³ (under 1 %
    for R/L < 0.2) and is left out.  ``torque`` defaults to the one that turns a sphere of
    the bead radius with surface speed 0.1 (a rotational Reynolds number ρ Ω R²/η ≈ 0.5).
    """
    scene = _suspension_scene(fluid, radius, 1, box, fluid.seed)
    model = build(scene).model
    frame = np.asarray(model.bodies.frames[0].particles)
    masses = particle_masses(model.system)
    if torque is None:
        torque = 8 * math.pi * eta * radius**3 * (0.1 / radius)
    turning = openmm.PythonForce(_Torque(frame, masses[frame], torque), {})
    turning.setName("torque on one sphere")
    model.system.addForce(turning)
    spin = _sphere_series(
        model, scene, platform, steps, equilibration, f"rotational drag R = {radius:g}",
        progress, lambda kinetics, v: float(kinetics.omega_lab[0, 2]),
    )  # fmt: skip
    omega = estimate(spin)
    zeta = torque / omega.mean
    r_h = (zeta / (8 * math.pi * eta)) ** (1 / 3)
    density = float(masses.sum()) / float(box) ** 3
    return {
        "method": "rotational drag, zeta_r = torque / Omega = 8 pi eta R_h^3",
        "bead_radius": radius,
        "hydrodynamic_radius": r_h,
        "hydrodynamic_radius_stderr": r_h * omega.stderr / omega.mean / 3,
        "drag_coefficient": zeta,
        "angular_velocity": omega.mean,
        "angular_velocity_stderr": omega.stderr,
        "torque": torque,
        "reynolds": density * omega.mean * r_h**2 / eta,
        "box": float(box),
        "eta_fluid": eta,
    }


# Hasimoto (1959) for a simple cubic array of spheres of radius R, period L: the drag is
# 6 π η R U / K(R/L), K(x) = 1 − 2.837 x + 4.19 x³ − 27.4 x⁶ (x = R/L; Zick & Homsy 1982)
HASIMOTO = (1.0, -2.837, 0.0, 4.19, 0.0, 0.0, -27.4)
SETTLING_SPEED = 0.07  # the default force's speed for a sphere of its bead radius


def hasimoto(x) -> float:
    """K(R/L) of :data:`HASIMOTO`: the periodic box's factor on a sphere's Stokes drag."""
    return float(np.polynomial.polynomial.polyval(x, HASIMOTO))


def _stokes_radius(drag: float, eta: float, box: float) -> float:
    """R with 6 π η R / K(R/L) = ``drag`` (the root below the box's fifth, where K > 0)."""
    from scipy.optimize import brentq

    return float(brentq(lambda r: 6 * math.pi * eta * r / hasimoto(r / box) - drag,
                        1e-6, 0.2 * box))  # fmt: skip


def sedimentation_radius(
    fluid: Scene,
    radius: float,
    box: float,
    eta: float,
    force: float | None = None,
    steps: int = 20000,
    equilibration: int = 1000,
    platform: str = "CPU",
    progress: bool = True,
) -> dict:
    """The hydrodynamic radius of one bead sphere from its settling speed.

    A force −f ẑ on each of the sphere's beads, F = n_b f on the sphere, and +F/N_fluid ẑ on
    each fluid bead, so that nothing accelerates the box (the back-flow of a periodic array
    of settling spheres, Hasimoto's setting).  The sphere settles at U = ⟨V_sphere − V_fluid⟩
    along z (V_fluid the fluid's mean velocity, sampled every 10 steps; stderr from pymbar's
    statistical inefficiency), and with the measured η, F = 6 π η R_h U / K(R_h/L) gives R_h
    (K: :func:`hasimoto`, 1 − 2.837 R/L + …, a 45 % correction at R/L = 0.17).  ``force``
    defaults to the one that settles a sphere of the bead radius at U ≈ 0.07 in this box:
    slower, and the sphere's thermal velocity sqrt(kT/M) (0.1 for R = 2) buries U in noise
    (measured: f = 0.018 per bead gave U = 0.098 ± 0.016 over 2000 steps against the 0.04
    that R_h = 1.6 implies); faster, and inertia adds to the drag (Re = ρ U R/η ≈ 0.5
    here; Oseen's first correction, 1 + 3 Re/8, is left out and the Reynolds number
    reported).
    """
    scene = _suspension_scene(fluid, radius, 1, box, fluid.seed)
    (solvent, body_type) = scene.types
    counted = build(scene).model
    n_body = sum(t == body_type for t in counted.bead_types)
    n_fluid = sum(t == solvent for t in counted.bead_types)
    if force is None:
        force = 6 * math.pi * eta * radius * SETTLING_SPEED / (hasimoto(radius / box) * n_body)
    pushed = [ForceSpec(kind="constant", force=[0.0, 0.0, -float(force)], types=[body_type]),
              ForceSpec(kind="constant", force=[0.0, 0.0, float(force) * n_body / n_fluid],
                        types=[solvent])]  # fmt: skip
    model = build(dataclasses.replace(scene, forces=pushed)).model
    masses = particle_masses(model.system)
    fluid_beads = np.array([t == solvent for t in model.bead_types])
    fluid_mass = masses[fluid_beads]

    def settling(kinetics, v: np.ndarray) -> float:
        return float(kinetics.velocity[0, 2] - fluid_mass @ v[fluid_beads, 2] / fluid_mass.sum())

    relative = _sphere_series(model, scene, platform, steps, equilibration,
                              f"sedimentation R = {radius:g}", progress, settling)  # fmt: skip
    speed = estimate(relative)
    total = force * n_body
    r_h = _stokes_radius(total / -speed.mean, eta, box)
    r_high = _stokes_radius(total / (-speed.mean + speed.stderr), eta, box)
    return {
        "method": "sedimentation: F = 6 pi eta R_h U / K(R_h/L), Hasimoto's periodic K",
        "bead_radius": radius,
        "hydrodynamic_radius": r_h,
        "hydrodynamic_radius_stderr": abs(r_high - r_h),
        "settling_velocity": speed.mean,
        "settling_velocity_stderr": speed.stderr,
        "force_per_bead": force,
        "force": total,
        "hasimoto_factor": hasimoto(r_h / box),
        "reynolds": float(masses.sum()) / float(box) ** 3 * abs(speed.mean) * r_h / eta,
        "box": float(box),
        "eta_fluid": eta,
        "samples": speed.n_samples,
    }


def suspension_series(
    fluid: Scene,
    fractions: Sequence[float],
    radius: float = 2.0,
    box: float = 12.0,
    rate: float = 0.1,
    steps: int = 20000,
    equilibration: int = 2000,
    output_dir: str | Path = "viscosity",
    progress: bool = True,
    hydrodynamic: dict | None = None,
) -> dict:
    """η_r at each nominal volume fraction (bead radius ``radius``) at one ``rate``.

    The fluid without spheres runs first in the same box at the same rate; each fraction
    places round(φ V / (4/3 π R³)) spheres.  φ is reported both from the bead radius and
    from the hydrodynamic radius (``hydrodynamic``: a :func:`hydrodynamic_radius` result);
    each row holds η_r ± stderr (errors of both η combined), the three curves at the
    hydrodynamic φ, the constraint part's share of σ_xy and the bodies' peculiar kT.
    """
    volume = box**3
    sphere_volume = 4.0 / 3.0 * math.pi * radius**3
    counts = sorted({max(1, round(f * volume / sphere_volume)) for f in fractions} | {0})
    rows = []
    for count in counts:
        scene = _suspension_scene(fluid, radius, count, box, fluid.seed)
        directory = Path(output_dir) / f"spheres_{count}"
        sheared = _measuring(scene, rate, steps, equilibration, 10, directory)
        row = _row(rate, run_scene(sheared, progress=progress))
        row["spheres"] = count
        row["phi_bead"] = count * sphere_volume / volume
        rows.append(row)
    fluid_row = rows[0]
    fluid_row.update(eta_r=1.0, eta_r_stderr=0.0)  # by definition; its error is in the others'
    for row in rows[1:]:
        ratio = row["eta"] / fluid_row["eta"]
        row["eta_r"] = ratio
        row["eta_r_stderr"] = ratio * math.hypot(
            row["eta_stderr"] / row["eta"], fluid_row["eta_stderr"] / fluid_row["eta"]
        )
    series = {"rate": rate, "radius": radius, "box": box, "rows": rows}
    return with_hydrodynamic_radius(series, hydrodynamic)


def with_hydrodynamic_radius(series: dict, hydrodynamic: dict | None) -> dict:
    """The series' φ from the hydrodynamic radius (the bead radius where none is given) and
    the three curves at that φ."""
    r_h = hydrodynamic["hydrodynamic_radius"] if hydrodynamic else series["radius"]
    for row in series["rows"]:
        row["phi_hydrodynamic"] = row["spheres"] * 4.0 / 3.0 * math.pi * r_h**3 / series["box"] ** 3
        phi = row["phi_hydrodynamic"]
        row.update(
            einstein=float(einstein(phi)),
            batchelor=float(batchelor(phi)),
            krieger_dougherty=float(krieger_dougherty(phi)),
        )
    series["hydrodynamic"] = hydrodynamic
    return series


def viscosity_study(
    scene: Scene | None = None,
    rates: Sequence[float] = DEFAULT_RATES,
    equilibrium: bool = False,
    steps: int = 2500,
    equilibration: int = 1000,
    equilibrium_steps: int = 20000,
    output_dir: str | Path = "viscosity",
    progress: bool = True,
) -> dict:
    """What ``openmm-dpd viscosity`` does: η at each rate (and from equilibrium), the flow
    curve and the profiles as PNGs in ``output_dir``; the result as a JSON-ready dict."""
    from ..plots import plot_flow_curve, plot_profiles

    scene = default_fluid_scene() if scene is None else scene
    directory = Path(output_dir)
    directory.mkdir(parents=True, exist_ok=True)
    rows, profiles = shear_viscosity(
        scene, rates, steps, equilibration, output_dir=directory, progress=progress
    )
    result = {
        "scene": scene.name,
        "dt": scene.integrator.dt,
        "lambda": scene.integrator.lambda_,
        "box": [float(x) for x in scene.box_lengths],
        "rows": rows,
    }
    if equilibrium:
        result["equilibrium"] = equilibrium_viscosity(
            scene, equilibrium_steps, equilibration, directory, progress
        )
    files = {"flow_curve": directory / "flow_curve.png", "profiles": directory / "profiles.png"}
    label = f"{scene.name}: dt = {scene.integrator.dt:g}, lambda = {scene.integrator.lambda_:g}"
    plot_flow_curve(files["flow_curve"], label, rows, result.get("equilibrium"))
    plot_profiles(files["profiles"], label, profiles, float(scene.box_lengths[1]))
    result["files"] = {k: v.name for k, v in files.items()}  # relative to output_dir
    return result


def suspension_study(
    fluid: Scene | None,
    fractions: Sequence[float],
    radius: float = 2.0,
    box: float = 12.0,
    rate: float = 0.1,
    steps: int = 20000,
    equilibration: int = 2000,
    drag_steps: int = 20000,
    output_dir: str | Path = "viscosity",
    progress: bool = True,
) -> dict:
    """What ``openmm-dpd viscosity --fractions`` does: the fluid's η at ``rate`` in the
    spheres' box, the hydrodynamic radius by drag at that η, the series of fractions
    (:func:`suspension_series`) and the η_r(φ) PNG with the three curves."""
    from ..plots import plot_relative_viscosity

    fluid = default_fluid_scene() if fluid is None else fluid
    directory = Path(output_dir)
    directory.mkdir(parents=True, exist_ok=True)
    series = suspension_series(
        fluid, fractions, radius, box, rate, steps, equilibration, directory, progress
    )
    fluid_eta = series["rows"][0]["eta"]  # the sphere-free run, same box and rate
    hydrodynamic = hydrodynamic_radius(
        fluid,
        radius,
        box,
        fluid_eta,
        steps=drag_steps,
        equilibration=equilibration,
        progress=progress,
    )
    series = with_hydrodynamic_radius(series, hydrodynamic)
    path = directory / "relative_viscosity.png"
    curves = {
        "Einstein 1 + 2.5φ": einstein,
        "Batchelor 1 + 2.5φ + 6.2φ²": batchelor,
        "Krieger–Dougherty, φ_m = 0.63": krieger_dougherty,
    }
    plot_relative_viscosity(path, series, curves)
    series["files"] = {"relative_viscosity": path.name}  # relative to output_dir
    return series
