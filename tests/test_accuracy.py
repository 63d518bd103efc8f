"""`openmm-dpd accuracy --quick`: the table's columns, errors that shrink with Δt, the
reference temperature table of the λ family, and an advisor whose pick meets its tolerance.

Statistical bounds use the measured standard errors (pymbar's statistical inefficiency):
a difference is significant beyond 3 combined standard errors."""

import csv
import json
import math

import pytest

from openmm_dpd.cli import main
from openmm_dpd.studies.accuracy import COLUMNS, advise


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("accuracy")
    code = main(["accuracy", "--quick", "--output-dir", str(out), "--json",
                 str(out / "accuracy.json"), "--no-progress"])  # fmt: skip
    assert code == 0
    return out, json.loads((out / "accuracy.json").read_text())


def _row(result, scheme, dt, lambda_=None):
    return next(
        r for r in result["rows"]
        if r["scheme"] == scheme and r["dt"] == dt and r["lambda"] == lambda_
    )  # fmt: skip


def _sigma(*rows):
    return math.sqrt(sum(r["kT_stderr"] ** 2 for r in rows))


def test_outputs_and_columns(quick):
    out, result = quick
    with open(out / "accuracy.csv") as handle:
        header = next(csv.reader(handle))
    assert tuple(header) == COLUMNS
    assert "| scheme | dt | lambda |" in (out / "accuracy.md").read_text()
    for name in ("accuracy_pareto.png", "accuracy_vs_dt.png"):
        assert (out / name).stat().st_size > 10_000
    schemes = {r["scheme"] for r in result["rows"]}
    assert schemes == {"lambda", "self-consistent", "openmm-dpdintegrator"}
    assert all(r["stable"] and r["ms_per_step"] > 0 for r in result["rows"])


def test_temperature_errors_shrink_with_the_time_step(quick):
    _, result = quick
    # dt = 0.02 against 0.1: the λ = 0.65 bias at 0.08 (~0.04) is too close to the noise of
    # a quick run (one CI run fell short of 3 combined standard errors); at 0.1 it is ~0.2
    for lam in (0.5, 0.65):
        small, large = _row(result, "lambda", 0.02, lam), _row(result, "lambda", 0.1, lam)
        assert abs(large["kT_error"]) - abs(small["kT_error"]) > 3 * _sigma(small, large)
    # the self-consistent update removes most of the λ scheme's bias at large Δt
    sc, plain = _row(result, "self-consistent", 0.08), _row(result, "lambda", 0.08, 0.5)
    assert abs(plain["kT_error"]) - abs(sc["kT_error"]) > 3 * _sigma(sc, plain)


@pytest.mark.parametrize("lam, low, high", [(0.5, 1.125, 1.129), (0.65, 1.041, 1.044)])
def test_lambda_scheme_matches_the_reference_table(quick, lam, low, high):
    # science reference §2, dt = 0.08 (LAMMPS, N = 3000 and 24000): within 3 standard errors
    row = _row(quick[1], "lambda", 0.08, lam)
    kT = 1.0 + row["kT_error"]
    assert low - 3 * row["kT_stderr"] <= kT <= high + 3 * row["kT_stderr"]


def test_the_advisor_pick_meets_its_tolerance_in_the_data(quick):
    _, result = quick
    advice = advise(result, kT_tolerance=0.05, pressure_tolerance=0.02)
    choice = advice["choice"]
    assert choice is not None
    row = _row(result, choice["scheme"], choice["dt"], choice["lambda"])
    assert abs(row["kT_error"]) + 2 * row["kT_stderr"] <= 0.05
    pressure_bound = abs(row["pressure_error"]) + 2 * row["pressure_stderr"] / row["pressure"]
    assert pressure_bound <= 0.02
    # and nothing cheaper met it
    for other in result["rows"]:
        if other["wall_s_per_time_unit"] < row["wall_s_per_time_unit"]:
            other_bound = (
                abs(other["pressure_error"]) + 2 * other["pressure_stderr"] / other["pressure"]
            )
            assert abs(other["kT_error"]) + 2 * other["kT_stderr"] > 0.05 or other_bound > 0.02
    assert advice["speedup_over_most_accurate"] >= 1.0 or choice == advice["most_accurate"]


def test_no_point_meets_an_impossible_tolerance(quick):
    assert advise(quick[1], kT_tolerance=1e-9, pressure_tolerance=1e-9)["choice"] is None


def test_bad_arguments_are_refused(capsys):
    assert main(["accuracy", "--quick", "--dts", "0.02,x"]) == 2
    assert "--dts" in capsys.readouterr().err
    assert main(["accuracy", "--quick", "--schemes", "leapfrog"]) == 2
    assert "leapfrog" in capsys.readouterr().err
