"""``fv points`` through the real entry point: outputs, the trace listing, and bad input."""

from __future__ import annotations

import csv
import json
import re
import subprocess
import sys

import ifcopenshell
import ifcopenshell.geom
import numpy as np
import pytest
from conftest import shared_data

from fv_bim.cli import main
from fv_bim.model import open_model

MINIMAL = "ifc/IOSfiles_539--rotated-studs--minimal-reproducible--augmented.ifc"
BOTTOM_PLATE = "3pruHvdPXEoeVAWsQGOUqg"  # IfcMember 'Bunnsvill' of the minimal DDS-CAD frame


def fv(*args: str) -> subprocess.CompletedProcess:
    """Run ``fv`` (the real entry point, as its own process) and capture its output."""
    return subprocess.run(
        [sys.executable, "-m", "fv_bim.cli", *args], capture_output=True, text=True, timeout=120
    )


def fv_here(capsys, *args: str) -> subprocess.CompletedProcess:
    """``fv`` in this process (the same ``main``; no interpreter start-up), captured alike."""
    status = main(list(args))
    captured = capsys.readouterr()
    return subprocess.CompletedProcess(["fv", *args], status, captured.out, captured.err)


def assert_one_line_error(result: subprocess.CompletedProcess, pattern: str) -> None:
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    assert re.search(pattern, lines[0]), lines[0]


def _geom_vertices(ifc, element) -> np.ndarray:
    """IfcOpenShell's own mesh of ``element``: (N, 3) float64 vertices, metres, world frame."""
    settings = ifcopenshell.geom.settings()
    settings.set("use-world-coords", True)
    shape = ifcopenshell.geom.create_shape(settings, element)
    return np.asarray(shape.geometry.verts, dtype=float).reshape(-1, 3)


def test_json_is_the_points_contract_and_matches_the_ifc(tmp_path):
    model_path = shared_data(MINIMAL)
    out = tmp_path / "points.json"
    result = fv("points", str(model_path), "--json", str(out))
    assert result.returncode == 0, result.stderr
    payload = json.loads(out.read_text())
    assert set(payload) == {"file", "schema", "unit_scale", "elements", "skipped"}
    assert (payload["schema"], payload["unit_scale"]) == ("IFC4", 0.001)
    # Read the file with IfcOpenShell alone: 12 members with a body, one assembly without.
    ifc = ifcopenshell.open(str(model_path))
    members = ifc.by_type("IfcMember")
    assembly = ifc.by_type("IfcElementAssembly")[0]
    assert len(members) == 12
    assert [e["global_id"] for e in payload["elements"]] == [m.GlobalId for m in members]
    for written, member in zip(payload["elements"], members, strict=True):
        assert set(written) == {"global_id", "ifc_class", "name", "source", "points"}
        assert (written["ifc_class"], written["name"], written["source"]) == (
            "IfcMember",
            member.Name,
            "extrusion",
        )
        # A rectangle profile extruded: its 8 box corners, where IfcOpenShell's mesh has them.
        points, mesh = np.array(written["points"]), _geom_vertices(ifc, member)
        assert points.shape == (8, 3)
        gaps = np.linalg.norm(points[:, None, :] - mesh[None, :, :], axis=2)
        assert gaps.min(axis=1).max() < 1e-6 and gaps.min(axis=0).max() < 1e-6
    plate = next(e for e in payload["elements"] if e["global_id"] == BOTTOM_PLATE)
    assert np.array(plate["points"])[:, 2].max() == pytest.approx(0.036, abs=1e-12)
    assert [s["global_id"] for s in payload["skipped"]] == [assembly.GlobalId]
    summary = result.stdout.strip().splitlines()[-1]
    assert re.fullmatch(
        r"IOSfiles_539--rotated-studs--minimal-reproducible--augmented\.ifc: 12 elements "
        r"\(brep 0, mapped 0, extrusion 12, tessellation 0, geom 0\), 1 skipped, \d+\.\d\d s",
        summary,
    )


def test_csv_has_one_row_per_point(tmp_path, capsys):
    out = tmp_path / "points.csv"
    assert (
        main(["points", str(shared_data(MINIMAL)), "--ifc-class", "IfcMember", "--csv", str(out)])
        == 0
    )
    rows = list(csv.DictReader(out.open()))
    assert list(rows[0]) == ["global_id", "ifc_class", "name", "source", "x", "y", "z"]
    assert len(rows) == 12 * 8 and {r["ifc_class"] for r in rows} == {"IfcMember"}
    plate = [r for r in rows if r["global_id"] == BOTTOM_PLATE]
    assert {r["name"] for r in plate} == {"Bunnsvill"} and len(plate) == 8
    assert max(float(r["z"]) for r in plate) == pytest.approx(0.036, abs=1e-12)


def test_trace_prints_the_entity_chain_of_every_point(capsys):
    assert main(["points", str(shared_data(MINIMAL)), "--element", BOTTOM_PLATE, "--trace"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith(f"{BOTTOM_PLATE}  IfcMember  Bunnsvill  extrusion  8 points")
    assert lines[1].startswith("    placement: #") and lines[1].count("IfcLocalPlacement") == 6
    point_lines = lines[2:10]
    assert all(
        re.fullmatch(
            r"    -?\d+\.\d{6} -?\d+\.\d{6} -?\d+\.\d{6}  #709 IfcMember"
            r" > #\d+ IfcProductDefinitionShape > #\d+ IfcShapeRepresentation"
            r" > #\d+ IfcExtrudedAreaSolid > #\d+ IfcRectangleProfileDef",
            line,
        )
        for line in point_lines
    ), point_lines


def test_elements_can_be_given_in_one_or_several_options(capsys):
    path = str(shared_data(MINIMAL))
    members = [m.GlobalId for m in open_model(path).file.by_type("IfcMember")[:3]]
    assert main(["points", path, "--element", *members[:2], "--element", members[2]]) == 0
    listed = [line.split()[0] for line in capsys.readouterr().out.splitlines()[:-1]]
    assert listed == members


def test_geom_elements_say_why_in_the_listing(capsys):
    path = shared_data("ifc/IOSfiles_602--wall--missing-subtraction--augmented.ifc")
    assert main(["points", str(path)]) == 0
    out = capsys.readouterr().out
    assert "geom" in out and "has openings (IfcRelVoidsElement)" in out
    assert re.search(
        r"3 elements \(brep 0, mapped 0, extrusion 0, tessellation 0, geom 3\), 0 skipped", out
    )


def test_several_models_print_a_summary_line_each(capsys):
    paths = [shared_data(MINIMAL), shared_data("ifc/bSI43_geographic-referencing-utm.ifc")]
    assert main(["points", *map(str, paths)]) == 0
    summaries = [
        line
        for line in capsys.readouterr().out.splitlines()
        if re.search(r"\.ifc: \d+ elements", line)
    ]
    assert [s.split(":")[0] for s in summaries] == [p.name for p in paths]


# --- bad input: one sentence on stderr, exit 2, no traceback -----------------------------


def test_missing_file(tmp_path):
    assert_one_line_error(
        fv("points", str(tmp_path / "absent.ifc")), r"absent\.ifc: no such file\."
    )


def test_not_ifc(tmp_path, capsys):
    path = tmp_path / "notes.ifc"
    path.write_text("these are not the plans you are looking for\n")
    assert_one_line_error(fv_here(capsys, "points", str(path)), r"notes\.ifc: is not an IFC file")


def test_truncated_ifc(tmp_path):
    text = shared_data(MINIMAL).read_text()
    path = tmp_path / "cut.ifc"
    path.write_text(text[: len(text) * 2 // 3])
    assert_one_line_error(fv("points", str(path)), r"cut\.ifc: the file is truncated")


def test_unsupported_schema(tmp_path, capsys):
    text = (
        shared_data(MINIMAL)
        .read_text()
        .replace("FILE_SCHEMA(('IFC4'))", "FILE_SCHEMA(('IFC4X3_RC1'))")
    )
    path = tmp_path / "rc1.ifc"
    path.write_text(text)
    assert_one_line_error(
        fv_here(capsys, "points", str(path)),
        r"IFC4X3_RC1 is not supported; expected one of IFC2X3, IFC4, IFC4X3",
    )


def test_unknown_global_id(capsys):
    result = fv_here(
        capsys, "points", str(shared_data(MINIMAL)), "--element", "0000000000000000000000"
    )
    assert_one_line_error(result, r"no element has GlobalId '0000000000000000000000'")


def test_element_without_body_is_an_error_when_asked_for_and_skipped_otherwise(tmp_path):
    model_path = shared_data(MINIMAL)
    assembly = open_model(model_path).file.by_type("IfcElementAssembly")[0].GlobalId
    result = fv("points", str(model_path), "--element", assembly)
    assert_one_line_error(result, rf"element '{re.escape(assembly)}' has no Body representation")
    out = tmp_path / "all.json"
    assert fv("points", str(model_path), "--json", str(out)).returncode == 0
    skipped = json.loads(out.read_text())["skipped"]
    assert skipped == [
        {
            "global_id": assembly,
            "reason": "has no Body representation (its geometry is in its 12 parts)",
        }
    ]


def test_model_without_length_unit_warns_which_unit_was_assumed(tmp_path):
    text = shared_data(MINIMAL).read_text()
    text = text.replace("#5=IFCUNITASSIGNMENT((#10,#11,#12));", "#5=IFCUNITASSIGNMENT((#11,#12));")
    path = tmp_path / "nounit.ifc"
    path.write_text(text)
    result = fv("points", str(path))
    assert result.returncode == 0, result.stderr
    assert (
        "warning: nounit.ifc: the project assigns no length unit; assumed metres (IFC's default)."
        in result.stderr
    )
    assert "12 elements" in result.stdout


def test_json_into_a_missing_folder_and_over_the_input_are_refused(tmp_path, capsys):
    model_path = shared_data(MINIMAL)
    assert_one_line_error(
        fv_here(capsys, "points", str(model_path), "--json", str(tmp_path / "no" / "p.json")),
        "does not exist",
    )
    assert_one_line_error(
        fv_here(capsys, "points", str(model_path), "--csv", str(model_path)), "overwrite an input"
    )


def test_json_with_several_models_is_refused(capsys):
    path = str(shared_data(MINIMAL))
    assert_one_line_error(
        fv_here(capsys, "points", path, path, "--json", "x.json"),
        r"--json writes one model's points",
    )


def test_module_entry_point_runs_too():
    result = subprocess.run(
        [sys.executable, "-m", "fv_bim.cli", "points", "--help"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0 and "--trace" in result.stdout
