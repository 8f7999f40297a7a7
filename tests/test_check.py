"""``fv check`` end to end on the bundled sample captures: verdicts, exit codes, bad input."""

from __future__ import annotations

import json
import subprocess
import sys

import ifcopenshell
import numpy as np
import pytest
from conftest import SAMPLE_MODELS

from fv_bim import cli
from fv_bim.check import check_capture, check_files
from fv_bim.model import open_model
from fv_bim.results import Registration
from fv_bim.writeback import read_deviation
from fv_vision.capture import load_capture
from fv_vision.errors import ElementError, FvError

CAPTURES = SAMPLE_MODELS / "captures"
MANIFEST = {e["name"]: e for e in json.loads((CAPTURES / "manifest.json").read_text())["captures"]}


def check_args(name: str, tmp_path, *extra: str) -> list[str]:
    entry = MANIFEST[name]
    return [
        "check",
        str(SAMPLE_MODELS / entry["model"]),
        str(CAPTURES / entry["capture"]),
        "--obs",
        str(CAPTURES / entry["observations"]),
        "--element",
        entry["element"],
        "--out",
        str(tmp_path / "out.ifc"),
        *extra,
    ]


def truth_corners(name: str) -> np.ndarray:
    truth = json.loads((CAPTURES / MANIFEST[name]["truth"]).read_text())
    built = truth["elements"][0]["as_built"]["project"]
    return np.vstack([built["outer"], *built["holes"]])


@pytest.fixture(scope="module")
def square_run():
    entry = MANIFEST["square_ok"]
    return check_files(
        SAMPLE_MODELS / entry["model"],
        CAPTURES / entry["capture"],
        obs_path=CAPTURES / entry["observations"],
        elements=[entry["element"]],
    )


def test_frame_built_as_planned_passes_with_millimetre_figures(square_run):
    _, run = square_run
    assembly = run.elements[0]
    assert run.passed
    assert assembly.ifc_class == "IfcElementAssembly"
    assert assembly.deviation.matched_vertices == 8  # 4 outer corners and 4 of the opening
    assert assembly.deviation.hausdorff < 0.006
    assert np.linalg.norm(assembly.deviation.offset) < 0.003
    assert {m.name for m in assembly.members} == {"bottom rail", "top rail", "stud 1", "stud 2"}


def test_measured_corners_are_where_the_frame_was_built(square_run):
    _, run = square_run
    measured = np.vstack(run.elements[0].measured_loops)
    true = truth_corners("square_ok")
    distances = np.linalg.norm(measured[:, None] - true[None], axis=2).min(axis=1)
    assert distances.max() < 0.006


def test_a_shifted_frame_reports_the_shift_as_its_offset():
    entry = MANIFEST["pentagon_shift_10mm"]
    _, run = check_files(
        SAMPLE_MODELS / entry["model"],
        CAPTURES / entry["capture"],
        obs_path=CAPTURES / entry["observations"],
        elements=[entry["element"]],
    )
    offset = run.elements[0].deviation.offset
    assert np.allclose(offset, [0.010, 0.0, 0.0], atol=0.003)
    assert run.passed  # 10 mm is within the default 20 mm


def test_a_moved_stud_is_the_member_that_fails(tmp_path):
    entry = MANIFEST["rectangle_stud_25mm"]
    _, run = check_files(
        SAMPLE_MODELS / entry["model"],
        CAPTURES / entry["capture"],
        obs_path=CAPTURES / entry["observations"],
        elements=[entry["element"]],
    )
    failing = [m for m in run.elements[0].members if not m.deviation.within_tolerance]
    assert [m.name for m in failing] == ["stud 2"]  # the centre stud, and no rail
    assert 0.020 < failing[0].deviation.mean < 0.030
    assert not run.passed


@pytest.mark.parametrize(("name", "status"), [("square_ok", 0), ("rectangle_stud_25mm", 1)])
def test_exit_status_says_pass_or_fail(name, status, tmp_path, capsys):
    report, html = tmp_path / "r.json", tmp_path / "r.html"
    assert (
        cli.main(check_args(name, tmp_path, "--report", str(report), "--html", str(html))) == status
    )
    printed = capsys.readouterr().out
    assert ("PASS" in printed) == (status == 0)
    written = ifcopenshell.open(str(tmp_path / "out.ifc"))
    model = open_model(tmp_path / "out.ifc")
    assert read_deviation(model, MANIFEST[name]["element"]) is not None
    assert written.by_guid(MANIFEST[name]["element"])
    entries = json.loads(report.read_text())["elements"]
    assert any(e["global_id"] == MANIFEST[name]["element"] for e in entries)
    assert html.read_text().startswith("<!DOCTYPE html>")


def test_a_tolerance_inside_the_band_is_inconclusive_and_fails_unless_accepted(
    square_run, tmp_path, capsys
):
    _, run = square_run
    frame = run.elements[0].deviation
    assert frame.verdict == "PASS" and 0 < frame.uncertainty < 0.02
    # A tolerance just above the measured figure lies inside its 95 % band.
    tight = f"{1000 * (frame.hausdorff + frame.uncertainty / 3):.2f}mm"
    args = check_args(
        "square_ok", tmp_path, "--tolerance", tight, "--report", str(tmp_path / "r.json")
    )
    assert cli.main(args) == 1
    printed = capsys.readouterr().out
    assert "inconclusive" in printed and "FAIL: " in printed
    entry = json.loads((tmp_path / "r.json").read_text())["elements"][0]
    assert entry["Verdict"] == "INCONCLUSIVE" and entry["WithinTolerance"] is True
    assert entry["DeviationUncertainty"] == pytest.approx(frame.uncertainty, rel=1e-6)
    values = read_deviation(open_model(tmp_path / "out.ifc"), MANIFEST["square_ok"]["element"])
    assert values["Verdict"] == "INCONCLUSIVE"
    # The pset rounds to 0.1 mm; the JSON report keeps full precision.
    assert values["DeviationUncertainty"] == pytest.approx(frame.uncertainty, abs=5e-5)
    accepted = check_args("square_ok", tmp_path, "--tolerance", tight, "--inconclusive", "pass")
    (tmp_path / "out.ifc").unlink()
    assert cli.main(accepted) == 0


def test_checking_the_same_frame_by_seed_finds_the_same_element(tmp_path, capsys):
    entry = MANIFEST["square_ok"]
    args = check_args("square_ok", tmp_path)
    at = args.index("--element")
    args[at : at + 2] = ["--seed", ",".join(map(str, entry["seed"]))]
    assert cli.main(args) == 0
    assert "square frame" in capsys.readouterr().out
    assert read_deviation(open_model(tmp_path / "out.ifc"), entry["element"]) is not None


def test_the_input_ifc_is_never_overwritten(tmp_path, capsys):
    entry = MANIFEST["square_ok"]
    model = SAMPLE_MODELS / entry["model"]
    before = model.read_bytes()
    args = check_args("square_ok", tmp_path)
    args[args.index("--out") + 1] = str(model)
    assert cli.main(args) == 2
    assert "overwrite" in capsys.readouterr().err
    assert model.read_bytes() == before


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (("--tolerance=-5mm",), "positive length"),
        (("--tolerance", "abc"), "positive length"),
        (("--tolerance", "20"), "did you mean 20mm"),
        (("--element", "3hYVfvu9bMtRgUEn0Jdi0D"), "check that element instead"),
        (("--out", "/no/such/folder/out.ifc"), "does not exist"),
        (("--element", "0000000000000000000000"), "no element has GlobalId"),
    ],
)
def test_bad_input_is_one_sentence_exit_2_and_nothing_written(change, message, tmp_path, capsys):
    args = check_args("square_ok", tmp_path)
    if change[0] in args:
        args[args.index(change[0]) + 1] = change[1]
    else:
        args += list(change)
    assert cli.main(args) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "out.ifc").exists()
    assert list(tmp_path.iterdir()) == []


def test_observations_that_do_not_join_the_stakes_are_refused(tmp_path, capsys):
    obs = tmp_path / "obs.csv"
    obs.write_text("name,u,v\nX1,100,100\nX2,200,100\nX3,300,200\n")
    args = check_args("square_ok", tmp_path / "sub")
    (tmp_path / "sub").mkdir()
    args[args.index("--obs") + 1] = str(obs)
    assert cli.main(args) == 2
    assert "X1" in capsys.readouterr().err


def test_an_element_outside_the_view_is_named_with_where_it_projects(square_run):
    model, run = square_run
    capture = load_capture(CAPTURES / MANIFEST["square_ok"]["capture"])
    turned = run.registration.matrix.copy()
    turned[:3, :3] = turned[:3, :3] @ np.diag([-1.0, 1.0, -1.0])  # the camera looks away
    away = Registration(matrix=turned, rms=0.001, residuals={})
    with pytest.raises(
        ElementError, match="not in view of the camera: its face (projects|is behind)"
    ):
        check_capture(
            model, capture, away, elements=[MANIFEST["square_ok"]["element"]], depth=run.depth
        )


def test_nothing_to_check_is_refused(square_run):
    model, run = square_run
    capture = load_capture(CAPTURES / MANIFEST["square_ok"]["capture"])
    with pytest.raises(FvError, match="nothing to check"):
        check_capture(model, capture, run.registration, depth=run.depth)


def test_fv_check_runs_as_a_command(tmp_path):
    done = subprocess.run(
        [sys.executable, "-m", "fv_bim.cli", *check_args("rectangle_stud_25mm", tmp_path)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 1, done.stderr
    assert "FAIL" in done.stdout and "stud 2" in done.stdout


def test_fv_demo_checks_every_sample_and_writes_the_reports(tmp_path, capsys):
    assert cli.main(["demo", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    for name in MANIFEST:
        assert name in printed
        assert (tmp_path / f"{name}.ifc").is_file()
        assert (tmp_path / f"{name}.html").is_file()
        assert json.loads((tmp_path / f"{name}.report.json").read_text())["elements"]
    # Each sample reads the verdict it was built to show; no observations file is read.
    table = printed[printed.rindex("capture ") :]
    for name, entry in MANIFEST.items():
        assert entry["verdict"].lower() in table.split(name)[1].split("\n")[0].lower()


def test_fv_demo_fails_when_a_sample_reads_another_verdict_than_it_was_built_to_show(
    tmp_path, capsys
):
    import shutil

    samples = tmp_path / "samples" / "captures"
    shutil.copytree(CAPTURES, samples, ignore=shutil.ignore_patterns("*.obs.csv"))
    for model in SAMPLE_MODELS.glob("*.ifc"):
        shutil.copy(model, samples.parent)
    manifest = json.loads((samples / "manifest.json").read_text())
    manifest["captures"] = [e for e in manifest["captures"] if e["name"] == "square_ok"]
    manifest["captures"][0]["verdict"] = "FAIL"
    (samples / "manifest.json").write_text(json.dumps(manifest))
    assert cli.main(["demo", "--out", str(tmp_path / "out"), "--samples", str(samples)]) == 1
    assert "square_ok: reads PASS, but the sample is built to show FAIL" in capsys.readouterr().err


def test_when_one_output_cannot_be_written_none_is(tmp_path, capsys):
    (tmp_path / "folder.html").mkdir()  # the HTML report's path is taken by a folder
    args = check_args(
        "square_ok",
        tmp_path,
        "--report",
        str(tmp_path / "r.json"),
        "--html",
        str(tmp_path / "folder.html"),
    )
    assert cli.main(args) == 2
    assert "is a folder" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["folder.html"]


def test_an_element_named_twice_is_checked_once(tmp_path, capsys):
    args = check_args("square_ok", tmp_path)
    at = args.index("--element")
    args.insert(at + 1, MANIFEST["square_ok"]["element"])
    assert cli.main(args) == 0
    assert capsys.readouterr().out.count("IfcElementAssembly square frame") == 1


def test_the_pset_says_how_much_of_the_frame_was_measured(square_run):
    _, run = square_run
    deviation = run.elements[0].deviation
    assert deviation.verdict == "PASS" and deviation.coverage > 0.95
    assert deviation.matched_vertices == deviation.planned_vertices == 8


def test_corners_hidden_by_a_board_in_front_are_unmeasured_never_guessed(square_run):
    model, run = square_run
    entry = MANIFEST["square_ok"]
    capture = load_capture(CAPTURES / entry["capture"])
    outer = run.elements[0].planned_px[0]
    cut = int(outer[:, 0].max() - 0.3 * np.ptp(outer[:, 0]))
    depth = run.depth.copy()
    depth[:, cut:] = np.nanmin(depth) - 0.3  # a board 0.3 m in front hides the right side
    hidden = check_capture(
        model, capture, run.registration, elements=[entry["element"]], depth=depth
    )
    frame = hidden.elements[0]
    assert frame.deviation.matched_vertices < frame.deviation.planned_vertices
    assert frame.deviation.coverage < 0.95
    seen = np.vstack(frame.measured_px)
    assert (seen[:, 0] < cut).all()  # no corner placed on the board's edge
    assert frame.deviation.hausdorff < 0.006  # what was seen is still where it was built
