"""Groot & Warren's standard DPD fluid through the Python API: <kT> and pressure with errors.

Run:  python examples/standard_fluid.py
"""

import openmm_dpd as dpd

model = dpd.standard_fluid(box=10.0, density=3.0, a=25.0, gamma=4.5, kT=1.0, seed=1)
simulation = dpd.create_simulation(model, dt=0.04, lambda_=0.65, platform="CPU")
simulation.step(500)  # equilibrate from random positions

recorder = dpd.ObservableReporter(model, reportInterval=1, pressure=True)
simulation.reporters.append(recorder)
simulation.step(2000)

for name, value in recorder.summary().items():
    print(f"{name:>8} = {value.mean:.4f} +- {value.stderr:.4f}  (g = {value.inefficiency:.1f})")
