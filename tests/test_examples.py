"""The scene examples under examples/ run as their docs say (short versions here: the
production steps cut, the physics checked only for its range; the docs show full runs)."""

from pathlib import Path

import pytest

from openmm_dpd.runner import run_scene
from openmm_dpd.scene import load_scene

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


@pytest.mark.parametrize(
    "name",
    ["standard_fluid", "binary_mixture", "polymer_solution", "suspension", "sheared_suspension"],
)
def test_example_runs_and_lands_in_the_physical_range(name, tmp_path):
    path = EXAMPLES / f"{name}.toml"
    assert f"openmm-dpd run examples/{name}.toml" in path.read_text()  # the documented command
    scene = load_scene(path)
    scene.integrator.equilibration = min(scene.integrator.equilibration, 100)
    result = run_scene(scene, steps=60, output_dir=tmp_path, progress=False)
    observables = result.summary["observables"]
    assert 0.8 < observables["kT"]["mean"] < 1.4  # started from random positions, 100 steps
    if "pressure" in observables:
        assert 15 < observables["pressure"]["mean"] < 35  # GW fluids at rho = 3 lie near 23.7
    if scene.shear is not None:  # the flow's stress has the sign of the rate
        assert result.summary["shear"]["eta"] > 0
    if "body_kT_translational" in observables:
        assert 0 < observables["body_kT_rotational"]["mean"] < 5
    for key, file in result.files.items():
        assert Path(file).exists(), key
