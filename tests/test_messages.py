"""The sentences ``fv`` says when the input is wrong in the ways people get it wrong: a GlobalId
a shell cut at its ``$``, one that is not in the model, a stakes file given as observations."""

from __future__ import annotations

import csv
import subprocess
import sys

import pytest
from conftest import SAMPLE_MODELS

CAPTURES = SAMPLE_MODELS / "captures"
RECTANGLE = SAMPLE_MODELS / "rectangle_extrusion.ifc"
STAKES = SAMPLE_MODELS / "rectangle_extrusion_stakes.csv"
STUD_2 = "2S$hMQbHTNpOfjKjV0_HAC"  # the moved stud of rectangle_extrusion.ifc


def fv(*args) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "fv_bim.cli", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=180,
    )


def one_line(done: subprocess.CompletedProcess) -> str:
    lines = done.stderr.strip().splitlines()
    errors = [line for line in lines if line.startswith("error:")]
    assert done.returncode == 2 and len(errors) == 1 and "Traceback" not in done.stderr, done.stderr
    return errors[0]


def check(*extra, element=STUD_2, tmp_path) -> subprocess.CompletedProcess:
    capture = CAPTURES / "rectangle_stud_25mm.npz"
    return fv(
        "check", RECTANGLE, capture, "--element", element, "--out", tmp_path / "o.ifc", *extra
    )


def test_a_globalid_cut_at_its_dollar_says_to_quote_it_and_names_the_whole_one(tmp_path):
    # What `fv check ... --element 2S$hMQbHTNp0fjKjV0_HAC` receives from a POSIX shell.
    cut = STUD_2.split("$")[0]
    line = one_line(check(element=cut, tmp_path=tmp_path))
    assert "'2S'" in line and "22 characters" in line and "single quotes" in line
    assert STUD_2 in line and f"fv points {RECTANGLE}" in line
    assert not (tmp_path / "o.ifc").exists()


def test_an_unknown_globalid_says_how_to_list_them(tmp_path):
    line = one_line(check(element="0" * 22, tmp_path=tmp_path))
    assert "no element has GlobalId '0000000000000000000000'" in line
    assert f"`fv points {RECTANGLE}`" in line and "quotes" not in line


@pytest.mark.parametrize("copy", ["same file", "same points", "with markers"])
def test_stakes_given_as_observations_are_named_as_such(tmp_path, copy):
    stakes = tmp_path / "stakes.csv"
    with STAKES.open() as source, stakes.open("w", newline="") as target:
        rows = list(csv.reader(source))
        keep = len(rows[0]) if copy == "with markers" else 4
        csv.writer(target).writerows(row[:keep] for row in rows)
    obs = stakes if copy == "same file" else tmp_path / "obs.csv"
    if obs != stakes:
        obs.write_text(stakes.read_text())
    extra = ("--stakes", stakes) if copy == "same file" else ()

    line = one_line(check("--obs", obs, *extra, tmp_path=tmp_path))

    assert str(obs) in line and "not in view" not in line
    expected = {
        "same file": "is the stakes file",
        "same points": "holds the stakes' surveyed coordinates",
        "with markers": "is a stakes file",
    }[copy]
    assert expected in line and "fv observe" in line
