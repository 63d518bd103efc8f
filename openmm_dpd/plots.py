"""Pictures (matplotlib, written as PNG): of a run (the observables over time, g(r), a snapshot
of a slab of the final configuration coloured by bead type), of an accuracy sweep, and of a
viscosity study (flow curve, velocity profiles, the periodic Poiseuille profile and its fit,
relative viscosity of suspensions).  Every
function takes data; none imports a study."""

from __future__ import annotations

import math
import os
from collections.abc import Sequence

import numpy as np

__all__ = [
    "pareto_front",
    "plot_accuracy",
    "plot_flow_curve",
    "plot_poiseuille",
    "plot_profiles",
    "plot_relative_viscosity",
    "plot_run",
]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt, figure, axis, path: str | os.PathLike, title: str) -> None:
    """Title and legend on ``axis``, then the figure as a PNG at ``path``, closed."""
    axis.set_title(title, fontsize=9)
    axis.legend(fontsize=7)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def _snapshot(axis, model, positions: np.ndarray) -> None:
    from .rigid import FRAME_TYPE

    box = model.box_lengths
    types = np.array(model.bead_types)
    beads = types != FRAME_TYPE
    wrapped = positions % box
    # a slab two cutoffs thick through the middle of the box, seen along z
    slab = beads & (np.abs(wrapped[:, 2] - box[2] / 2) < 1.0)
    for k, name in enumerate(sorted(set(types[beads]))):
        chosen = slab & (types == name)
        axis.scatter(
            wrapped[chosen, 0], wrapped[chosen, 1], s=6, color=f"C{k}", label=name, linewidths=0
        )
    axis.set_xlim(0, box[0])
    axis.set_ylim(0, box[1])
    axis.set_aspect("equal")
    axis.set_xlabel("x")
    axis.set_ylabel("y")
    axis.set_title("slab |z − L/2| < 1 at the end")
    axis.legend(loc="upper right", fontsize=7, markerscale=2)


def plot_run(
    path: str | os.PathLike,
    title: str,
    recorder,
    dt: float,
    rdf,
    model,
    positions: np.ndarray,
    profile: dict | None = None,
) -> None:
    """Write a PNG of the run: kT (and pressure) against time, g(r) if collected, the flow
    profile of a sheared run (``profile``: ``y``, ``u``, ``u_stderr``, ``rate``, ``length_y``),
    and the final configuration's middle slab."""
    plt = _pyplot()
    with_rdf = rdf is not None and rdf.frames
    panels = 2 + bool(with_rdf) + (profile is not None)
    figure, axes = plt.subplots(1, panels, figsize=(4.2 * panels, 3.6))
    time = np.array(recorder.steps) * dt
    axis = axes[0]
    axis.plot(time, recorder.samples["kT"], lw=0.8, color="C0")
    axis.axhline(model.params.kT, color="k", lw=0.6, ls="--")
    axis.set_xlabel("time")
    axis.set_ylabel("kT", color="C0")
    if "pressure" in recorder.samples:
        twin = axis.twinx()
        twin.plot(time, recorder.samples["pressure"], lw=0.8, color="C3")
        twin.set_ylabel("pressure", color="C3")
    axis.set_title("observables")
    if profile is not None:
        axis = axes[1]
        rate = profile["rate"]
        _draw_profile(axis, profile, rate, profile["length_y"], "C0", "measured, ±2 stderr",
                      f"γ̇ (y − L_y/2), γ̇ = {rate:g}")  # fmt: skip
        axis.set_xlabel("y")
        axis.set_ylabel("u_x(y)")
        axis.set_title("flow profile")
        axis.legend(fontsize=7)
    if with_rdf:
        axis = axes[-2]
        for key, (r, g) in rdf.compute().items():
            axis.plot(r, g, lw=1.0, label=key)
        axis.axhline(1.0, color="k", lw=0.6, ls="--")
        axis.set_xlabel("r")
        axis.set_ylabel("g(r)")
        axis.set_title(f"g(r), {rdf.frames} frames")
        axis.legend(fontsize=7)
    _snapshot(axes[-1], model, positions)
    figure.suptitle(title)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def plot_accuracy(result: dict, pareto_path, dt_path) -> None:
    """Two PNGs of an accuracy sweep: |kT error| and |pressure error| against wall time per
    unit of simulated time (Pareto front marked), and |kT error| against Δt for each λ and
    scheme."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in result["rows"] if r["stable"]]

    def label(row):
        return row["scheme"] if row["lambda"] is None else f"λ = {row['lambda']:g}"

    figure, axes = plt.subplots(1, 2, figsize=(10, 4))
    for axis, error, name in ((axes[0], "kT_error", "|⟨kT⟩ − kT|"),
                              (axes[1], "pressure_error", "|Δp| / p_ref")):  # fmt: skip
        groups = sorted({label(r) for r in rows})
        for k, group in enumerate(groups):
            chosen = [r for r in rows if label(r) == group and r[error] is not None]
            axis.scatter(
                [r["wall_s_per_time_unit"] for r in chosen],
                [max(abs(r[error]), 1e-6) for r in chosen],
                s=18, color=f"C{k}", label=group,
            )  # fmt: skip
        front = pareto_front(rows, error)
        axis.plot(
            [r["wall_s_per_time_unit"] for r in front],
            [max(abs(r[error]), 1e-6) for r in front],
            color="k", lw=0.8, ls="--", label="Pareto front",
        )  # fmt: skip
        axis.set_xscale("log")
        axis.set_yscale("log")
        axis.set_xlabel("wall seconds per unit of simulated time")
        axis.set_ylabel(name)
        axis.legend(fontsize=7)
    figure.suptitle(f"accuracy against cost: {result['scene']}")
    figure.tight_layout()
    figure.savefig(pareto_path, dpi=110)
    plt.close(figure)

    figure, axis = plt.subplots(figsize=(5.5, 4))
    for k, group in enumerate(sorted({label(r) for r in rows})):
        chosen = sorted((r for r in rows if label(r) == group), key=lambda r: r["dt"])
        axis.errorbar(
            [r["dt"] for r in chosen],
            [r["kT_error"] for r in chosen],
            yerr=[2 * r["kT_stderr"] for r in chosen],
            marker="o", ms=3, lw=1, capsize=2, color=f"C{k}", label=group,
        )  # fmt: skip
    axis.axhline(0.0, color="k", lw=0.6)
    axis.set_xlabel("Δt")
    axis.set_ylabel("⟨kT⟩ − kT (± 2 stderr)")
    axis.set_title(f"temperature error: {result['scene']}")
    axis.legend(fontsize=7)
    figure.tight_layout()
    figure.savefig(dt_path, dpi=110)
    plt.close(figure)


def pareto_front(rows: Sequence[dict], error: str = "kT_error") -> list[dict]:
    """The stable points that no other point beats in both cost and |error|."""
    stable = sorted(
        (r for r in rows if r["stable"] and r[error] is not None),
        key=lambda r: r["wall_s_per_time_unit"],
    )
    front, best = [], math.inf
    for row in stable:
        if abs(row[error]) < best:
            front.append(row)
            best = abs(row[error])
    return front


def plot_flow_curve(
    path: str | os.PathLike, title: str, rows: Sequence[dict], equilibrium: dict | None = None
) -> None:
    """η(γ̇) ± 2 stderr from shear, and the equilibrium estimate as a band."""
    plt = _pyplot()
    figure, axis = plt.subplots(figsize=(5.0, 3.8))
    rates = [r["rate"] for r in rows]
    axis.errorbar(
        rates,
        [r["eta"] for r in rows],
        yerr=[2 * r["eta_stderr"] for r in rows],
        marker="o",
        ms=4,
        lw=1,
        capsize=3,
        color="C0",
        label="Lees–Edwards shear, ±2 stderr",
    )
    if equilibrium is not None:
        eta, err = equilibrium["eta"], equilibrium["eta_stderr"]
        axis.axhspan(
            eta - 2 * err,
            eta + 2 * err,
            color="C1",
            alpha=0.25,
            label=f"{equilibrium['method']} (equilibrium), ±2 stderr",
        )
        axis.axhline(eta, color="C1", lw=1)
    axis.set_xscale("log")
    axis.set_xlabel("shear rate γ̇")
    axis.set_ylabel("η = ⟨σ_xy⟩ / γ̇")
    _save(plt, figure, axis, path, title)


def _draw_profile(axis, profile: dict, rate: float, length_y: float, color: str, label: str,
                  line_label: str | None = None) -> None:  # fmt: skip
    """A measured u_x(y) (± 2 stderr) and, as a line, the imposed γ̇ (y − L_y/2)."""
    axis.errorbar(np.asarray(profile["y"]), profile["u"],
                  yerr=2 * np.asarray(profile["u_stderr"]), fmt="o", ms=3, capsize=2,
                  color=color, label=label)  # fmt: skip
    line = np.array([0.0, length_y])
    axis.plot(line, rate * (line - 0.5 * length_y), color=color if line_label is None else "k",
              lw=0.8, label=line_label)  # fmt: skip


def plot_profiles(path: str | os.PathLike, title: str, profiles: dict, length_y: float) -> None:
    """Measured u_x(y) of each rate (± 2 stderr) against the imposed γ̇ (y − L_y/2)."""
    plt = _pyplot()
    figure, axis = plt.subplots(figsize=(5.0, 3.8))
    for k, (rate, profile) in enumerate(sorted(profiles.items())):
        _draw_profile(axis, profile, rate, length_y, f"C{k}", f"γ̇ = {rate:g}")
    axis.set_xlabel("y")
    axis.set_ylabel("u_x(y); lines: γ̇ (y − L_y/2)")
    _save(plt, figure, axis, path, title)


def plot_poiseuille(
    path: str | os.PathLike, title: str, profile: np.ndarray, eta: float, eta_stderr: float
) -> None:
    """A periodic Poiseuille profile (columns y, u_x, stderr, fit: its CSV) ± 2 stderr, with
    the two fitted parabolas."""
    plt = _pyplot()
    figure, axis = plt.subplots(figsize=(5.0, 3.8))
    y, u, stderr, fit = np.asarray(profile, dtype=float).T
    axis.errorbar(y, u, yerr=2 * stderr, fmt="o", ms=3, capsize=2, label="measured, ±2 stderr")
    axis.plot(y, fit, "k-", lw=0.8, label=f"two parabolas: η = {eta:.3f} ± {eta_stderr:.3f}")
    axis.axhline(0.0, color="0.7", lw=0.5)
    axis.set_xlabel("y")
    axis.set_ylabel("u_x(y)")
    _save(plt, figure, axis, path, title)


def plot_walls(
    path: str | os.PathLike, title: str, profile: np.ndarray, planes, label: str
) -> None:
    """A flow between walls (columns y, u_x, stderr, density, fit: its CSV): u_x ± 2 stderr
    with its fit (``label``) above, the free beads' density below, the wall planes dashed."""
    plt = _pyplot()
    figure, (top, bottom) = plt.subplots(2, 1, figsize=(5.0, 5.6), sharex=True)
    y, u, stderr, density, fit = np.asarray(profile, dtype=float).T
    inside = density > 0
    top.errorbar(y[inside], u[inside], yerr=2 * stderr[inside], fmt="o", ms=3, capsize=2,
                 label="measured, ±2 stderr")  # fmt: skip
    top.plot(y, fit, "k-", lw=0.8, label=label)
    top.set_ylabel("u_x(y)")
    bottom.plot(y[inside], density[inside], "o-", ms=3, lw=0.8, label="free beads")
    bottom.set_ylabel("number density")
    bottom.set_xlabel("y")
    for axis in (top, bottom):
        for plane in planes:
            axis.axvline(plane, color="0.5", ls="--", lw=0.8)
    bottom.legend(fontsize=7)
    _save(plt, figure, top, path, title)


def plot_relative_viscosity(path: str | os.PathLike, series: dict, curves: dict) -> None:
    """η_r ± 2 stderr against the hydrodynamic φ, with the classical curves (name → f(φ))."""
    plt = _pyplot()
    figure, axis = plt.subplots(figsize=(5.0, 3.8))
    rows = series["rows"]
    phi = np.array([r["phi_hydrodynamic"] for r in rows])
    axis.errorbar(
        phi,
        [r["eta_r"] for r in rows],
        yerr=[2 * r["eta_r_stderr"] for r in rows],
        fmt="o",
        ms=4,
        capsize=3,
        color="k",
        label="DPD, ±2 stderr",
    )
    grid = np.linspace(0.0, max(phi.max() * 1.1, 0.05), 100)
    for k, (name, curve) in enumerate(curves.items()):
        axis.plot(grid, curve(grid), color=f"C{k}", lw=1, label=name)
    axis.set_xlabel("φ (hydrodynamic radius)")
    axis.set_ylabel("η_r = η / η_fluid")
    axis.set_title(
        f"spheres of bead radius {series['radius']:g}, γ̇ = {series['rate']:g}", fontsize=9
    )
    axis.legend(fontsize=7)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
