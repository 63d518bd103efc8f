"""Pictures of a run (matplotlib, written as PNG): the observables over time, g(r), and a
snapshot of a slab of the final configuration coloured by bead type."""

from __future__ import annotations

import os

import numpy as np

__all__ = ["plot_run"]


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
) -> None:
    """Write a PNG of the run: kT (and pressure) against time, g(r) if collected, and the
    final configuration's middle slab."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = 3 if rdf is not None and rdf.frames else 2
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
    if panels == 3:
        axis = axes[1]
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
