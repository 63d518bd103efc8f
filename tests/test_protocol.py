"""The step's protocol between the integrator's script and the native pair force is defined
once, in ``native/openmmapi/include/openmm_dpd/DPDProtocol.h`` (parameter names, the marks of
``dpd_evaluation``, the form flags of ``dpd_form``, the reserved groups): the C++ includes it,
the SWIG module exports it, and Python reads that file (``openmm_dpd._protocol``).  This test
checks that the SWIG module's values are the ones Python read, that no other file defines a
protocol value, and that the script and the kernels name marks, never bare numbers."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from test_native import needs_plugin

from openmm_dpd import _native, _protocol

ROOT = Path(__file__).resolve().parents[1]
HEADER = ROOT / "native" / "openmmapi" / "include" / "openmm_dpd" / "DPDProtocol.h"


def _cpp_name(python_name: str) -> str:
    """The header's name of a Python constant (the SWIG module exports it under it)."""
    words = python_name.split("_")
    for suffix in ("MARK", "FORM"):
        if words[-1] == suffix:
            words = words[:-1]
    special = {"KT": "KT"}
    return "".join(special.get(w, w.capitalize()) for w in words)


def test_python_reads_every_constant_of_the_header():
    text = HEADER.read_text()
    defined = re.findall(r"^constexpr [\w *]+ (\w+) = ", text, re.M)
    members = [
        m.split("=")[0].strip()
        for body in re.findall(r"^enum \w+ \{([^}]*)\};$", text, re.M)
        for m in body.split(",")
    ]
    assert len(_protocol.CONSTANTS) == len(defined) + len(members) > 20
    assert {_cpp_name(name) for name in _protocol.CONSTANTS} == set(defined) | set(members)
    assert _protocol.header_path() == HEADER


@needs_plugin
@pytest.mark.parametrize("name", sorted(_protocol.CONSTANTS))
def test_the_swig_module_exports_the_values_python_read(name):
    module = _native._load()
    assert getattr(module, _cpp_name(name)) == getattr(_protocol, name)


@needs_plugin
def test_the_force_returns_the_protocol_values():
    force = _native._load().DPDPairForce
    assert force.stepParameter() == _protocol.STEP_PARAMETER
    assert force.formParameter() == _protocol.FORM_PARAMETER
    assert force.stateGroup() == _protocol.STATE_GROUP
    assert force.wrapInterval() == _protocol.WRAP_INTERVAL


def test_no_other_file_defines_a_protocol_value():
    strings = {v for v in _protocol.CONSTANTS.values() if isinstance(v, str) and len(v) > 1}
    python = [p for p in (ROOT / "openmm_dpd").rglob("*.py") if p.name != "_protocol.py"]
    native = [
        p
        for p in (ROOT / "native").rglob("*")
        if p.suffix in {".h", ".cpp", ".cc", ".i"} and p.name != "DPDProtocol.h"
    ]
    assert python and native
    for path in python + native:
        text = path.read_text()
        for value in strings:
            # a definition: the name in quotes, assigned or returned (docs may mention it)
            assert not re.search(rf'(=|return)\s*"{value}"', text), (path, value)
        for name in _protocol.CONSTANTS:
            if path.suffix == ".py":
                assert not re.search(rf"^{name}\s*=", text, re.M), (path, name)
        assert not re.search(r"enum (Mark|Form)\b", text), path
        assert not re.search(r"\b(stateGroup|wrapInterval)\(\) \{ return \d", text), path


def test_the_script_and_the_kernels_name_their_marks():
    script = (ROOT / "openmm_dpd" / "integrator.py").read_text()
    # every assignment of dpd_evaluation or dpd_form takes a named constant
    bare = re.findall(r"addComputeGlobal\((EVALUATION|FORM)_PARAMETER, \"", script)
    assert bare == []
    sources = [
        path
        for path in (ROOT / "native").rglob("*")
        if path.suffix in {".h", ".cpp", ".cc"} and path.name != "DPDProtocol.h"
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
