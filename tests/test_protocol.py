"""The step's protocol between the integrator's script and the native pair force is defined
once, in ``native/openmmapi/include/openmm_dpd/DPDPairForce.h`` (parameter names, the marks of
``dpd_evaluation``, the form flags of ``dpd_form``, the reserved groups), and exported through
the plugin's SWIG module.  Python keeps the copy the numba route needs where no plugin was
built (``openmm_dpd.forces``): this test ties every name and number of it to the header's,
and checks that the script and the kernels name marks, never bare numbers."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from test_native import needs_plugin

from openmm_dpd import _native
from openmm_dpd import forces as protocol

ROOT = Path(__file__).resolve().parents[1]

PARAMETERS = {
    "STEP_PARAMETER": "stepParameter",
    "SEED_PARAMETER": "seedParameter",
    "KT_PARAMETER": "kTParameter",
    "DT_PARAMETER": "dtParameter",
    "ITERATION_PARAMETER": "iterationParameter",
    "EVALUATION_PARAMETER": "evaluationParameter",
    "LAMBDA_PARAMETER": "lambdaParameter",
    "KERNEL_STEPS_PARAMETER": "kernelStepsParameter",
    "STEPS_DONE_PARAMETER": "stepsDoneParameter",
    "FORM_PARAMETER": "formParameter",
    "STATE_GROUP": "stateGroup",
}
NUMBERS = {
    "PLAIN_MARK": "Plain",
    "CURRENT_MARK": "Current",
    "PREDICTED_MARK": "Predicted",
    "DRIFT_MARK": "Drift",
    "KICK_MARK": "Kick",
    "END_MARK": "End",
    "CHECK_MARK": "Check",
    "FORM_KERNEL_STEPS": "KernelSteps",
    "FORM_PAIR_ONLY": "PairOnly",
    "FORM_TRACKS_MOVES": "TracksMoves",
    "FORM_DECLARED": "Declared",
}


@needs_plugin
@pytest.mark.parametrize("name", sorted(PARAMETERS) + sorted(NUMBERS))
def test_the_python_protocol_is_the_headers(name):
    force = _native._load().DPDPairForce
    header = (
        getattr(force, PARAMETERS[name])() if name in PARAMETERS else getattr(force, NUMBERS[name])
    )
    assert getattr(protocol, name) == header


def test_the_script_and_the_kernels_name_their_marks():
    script = (ROOT / "openmm_dpd" / "integrator.py").read_text()
    # every assignment of dpd_evaluation or dpd_form takes a named constant
    bare = re.findall(r"addComputeGlobal\((EVALUATION|FORM)_PARAMETER, \"", script)
    assert bare == []
    sources = [
        path
        for path in (ROOT / "native").rglob("*")
        if path.suffix in {".h", ".cpp", ".cc"} and "DPDPairForce.h" not in path.name
    ]
    assert sources
    for path in sources:
        text = path.read_text()
        assert not re.search(r"(evaluation|mark) [!=]= [0-9]", text), path


def test_the_force_takes_its_form_from_the_declaration_alone():
    # not from the script's text, nor the platform's name (the force count only checks the
    # declared form against the System: a force added after the integrator was made)
    api = [p for p in (ROOT / "native" / "openmmapi").rglob("*") if p.suffix in {".h", ".cpp"}]
    for path in api:
        text = path.read_text()
        assert "getComputationStep" not in text, path
        assert "getPlatform().getName()" not in text, path
