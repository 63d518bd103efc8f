"""This package's run and the LAMMPS run of the same scene, side by side
(``openmm-dpd compare-lammps``): run the scene, export it, run the deck under MPI, read it
back, and compare kT, the pressure, the bodies' kT, g(r) and, under shear, η and the flow
profile within the combined standard error.

Both runs start from the same state (the export writes the state ``openmm-dpd run`` starts
from) and sample the same steps; their noise differs (per rank in LAMMPS), so they agree in
statistics, not in trajectory.  A difference is reported in units of the combined standard
error sqrt(s₁² + s₂²), each s from the run's own samples with its correlation time (pymbar's
statistical inefficiency, :func:`openmm_dpd.observables.estimate`).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

from ..export import export_lammps, find_lammps, run_lammps, summarize_lammps
from ..runner import run_scene
from ..scene import Scene

__all__ = ["COMPARED", "compare_with_lammps", "comparison_rows", "markdown_table"]

COMPARED = ("kT", "pressure", "body_kT_translational", "body_kT_rotational")


def comparison_rows(ours: dict, theirs: dict) -> list[dict]:
    """One row per observable both summaries hold (kT, pressure, the bodies' kT, then the
    g(r) means within the cutoff): both means and standard errors, the difference
    (LAMMPS − openmm-dpd), the combined standard error and the difference in its units."""
    pairs = [
        (name, ours["observables"][name], theirs["observables"][name])
        for name in COMPARED
        if name in ours["observables"] and name in theirs["observables"]
    ]
    for name, entry in _shear_rows(ours).items():
        other = _shear_rows(theirs).get(name)
        if other is not None:
            pairs.append((name, entry, other))
    if "rdf" in ours and "rdf" in theirs:
        for key, entry in ours["rdf"]["within_cutoff"].items():
            if key in theirs["rdf"]["within_cutoff"]:
                pairs.append((f"g(r < r_c) {key}", entry, theirs["rdf"]["within_cutoff"][key]))
    rows = []
    for name, one, two in pairs:
        row = {
            "observable": name,
            "openmm_dpd": one["mean"],
            "openmm_dpd_stderr": one["stderr"],
            "lammps": two["mean"],
            "lammps_stderr": two["stderr"],
            "difference": None,
            "combined_stderr": None,
            "z": None,
        }
        if None not in (one["mean"], two["mean"], one["stderr"], two["stderr"]):
            combined = math.hypot(one["stderr"], two["stderr"])
            row.update(difference=two["mean"] - one["mean"], combined_stderr=combined)
            row["z"] = row["difference"] / combined if combined > 0 else None
        rows.append(row)
    return rows


def _shear_rows(summary: dict) -> dict[str, dict]:
    """A sheared run's η on the imposed rate, its profile's slope, and η on that measured
    rate (LAMMPS's sliding boundary can slip, so the fair comparison is on the rate the
    fluid really has), as summary entries (mean, stderr)."""
    shear = summary.get("shear")
    if not shear or "eta" not in shear:
        return {}
    rows = {"eta": {"mean": shear["eta"], "stderr": shear["eta_stderr"]}}
    profile = shear.get("profile")
    if profile:
        slope, slope_err = profile["slope"], profile["slope_stderr"]
        rows["profile slope"] = {"mean": slope, "stderr": slope_err}
        eta = shear["eta"] * shear["rate"] / slope
        relative = math.hypot(shear["eta_stderr"] / shear["eta"], slope_err / slope)
        rows["eta (measured rate)"] = {"mean": eta, "stderr": abs(eta) * relative}
    return rows


def compare_with_lammps(
    scene: Scene,
    output_dir: str | Path,
    *,
    steps: int | None = None,
    equilibration: int | None = None,
    ranks: int = 2,
    force: bool = False,
    progress: bool = False,
    timeout: float | None = None,
) -> dict:
    """Run ``scene`` here (into ``output_dir/openmm-dpd``) and under LAMMPS on ``ranks`` MPI
    ranks (the deck in ``output_dir/lammps``; refused there if the folder is not empty,
    unless ``force``), and compare them.  ``steps`` and ``equilibration`` override the
    scene's.  Raises :class:`~openmm_dpd.export.LammpsNotFoundError` (saying how to install
    LAMMPS) before anything runs when LAMMPS is missing."""
    find_lammps()
    spec = scene.integrator
    spec = dataclasses.replace(
        spec,
        steps=spec.steps if steps is None else int(steps),
        equilibration=spec.equilibration if equilibration is None else int(equilibration),
    )
    scene = dataclasses.replace(scene, integrator=spec)
    directory = Path(output_dir)
    deck = export_lammps(scene, directory / "lammps", force=force)
    ours = run_scene(scene, output_dir=directory / "openmm-dpd", progress=progress).summary
    run_lammps(deck.directory, deck.files["input"], ranks=ranks, timeout=timeout)
    theirs = summarize_lammps(deck.directory)
    return {
        "scene": scene.name,
        "name": deck.name,
        "ranks": ranks,
        "steps": spec.steps,
        "equilibration": spec.equilibration,
        "dt": spec.dt,
        "n_beads": theirs["n_beads"],
        "rows": comparison_rows(ours, theirs),
        "ms_per_step": {"openmm-dpd": ours["ms_per_step"], "lammps": theirs["ms_per_step"]},
        "openmm_dpd": ours,
        "lammps": theirs,
        "directory": str(directory),
    }


def _value(mean, stderr) -> str:
    if mean is None:
        return "–"
    return f"{mean:.4f} ± {stderr:.4f}" if stderr is not None else f"{mean:.4f}"


def markdown_table(result: dict) -> str:
    """The comparison as a Markdown table with a line saying what was run."""
    lines = [
        f"{result['scene']}: N = {result['n_beads']}, {result['equilibration']} + "
        f"{result['steps']} steps of dt = {result['dt']}, LAMMPS on {result['ranks']} MPI ranks",
        "",
        f"| observable | openmm-dpd | LAMMPS ({result['ranks']} ranks) | difference | "
        "combined s.e. | difference / s.e. |",
        "|---|---|---|---|---|---|",
    ]
    for row in result["rows"]:
        difference = "–" if row["difference"] is None else f"{row['difference']:+.4f}"
        combined = "–" if row["combined_stderr"] is None else f"{row['combined_stderr']:.4f}"
        z = "–" if row["z"] is None else f"{row['z']:+.1f}"
        lines.append(
            f"| {row['observable']} | {_value(row['openmm_dpd'], row['openmm_dpd_stderr'])} | "
            f"{_value(row['lammps'], row['lammps_stderr'])} | {difference} | {combined} | {z} |"
        )
    return "\n".join(lines)
