"""A binary A/B mixture built by hand and run inside a plain openmm.app.Simulation.

Run:  python examples/custom_mixture.py
"""

import numpy as np
import openmm
from openmm import app

import openmm_dpd as dpd

params = dpd.DPDParameters(kT=1.0)
params.add_type("A", mass=1.0)
params.add_type("B", mass=1.0)
params["A", "A"] = dict(a=25.0, gamma=4.5)
params["B", "B"] = dict(a=25.0, gamma=4.5)
params["A", "B"] = dict(a=40.0, gamma=4.5)  # a_AB > a_AA: the two kinds demix

rng = np.random.default_rng(1)
box = [8.0, 8.0, 8.0]
beads = ["A"] * 768 + ["B"] * 768
model = dpd.build_system(params, beads, box, seed=1)
integrator = dpd.DPDVerletIntegrator(model.system, dt=0.04, lambda_=0.65)
simulation = app.Simulation(
    model.topology, model.system, integrator, openmm.Platform.getPlatformByName("CPU")
)
if model.pair.route == "numba":  # no plugin built: its PythonForce reads this Context
    integrator.bind(simulation.context)
simulation.context.setPositions(rng.random((len(beads), 3)) * box)
simulation.context.setVelocitiesToTemperature(dpd.kelvin(1.0), 1)
simulation.step(300)
recorder = dpd.ObservableReporter(model, reportInterval=5)
simulation.reporters.append(recorder)
simulation.step(1000)
temperature = recorder.summary()["kT"]
print(f"<kT> = {temperature.mean:.4f} +- {temperature.stderr:.4f}")
