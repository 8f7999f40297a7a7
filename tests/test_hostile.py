"""Corrupted IFC plans through the real ``fv`` entry point: one sentence and exit 2, never a
traceback or the "unexpected ..., report it" handler, and no output file.

Each hostile file is written here from ``sample_models/square_extrusion.ifc`` (a metre model:
an assembly of four extruded boards); the fuzz run that found these classes is the source of
the corruptions. The bottom rail (``#18``, placed by ``#104``, extruded by ``#25``) is the
element each corruption hits.
"""

from __future__ import annotations

import subprocess
import sys

import pytest
from conftest import SAMPLE_MODELS

from fv_bim.model import open_model

SAMPLE = SAMPLE_MODELS / "square_extrusion.ifc"
CAPTURES = SAMPLE_MODELS / "captures"
FRAME = "2wm$rOUkDVYxf97ugwTJKF"
BOTTOM_RAIL = "1Fmj57K4LIHBt$8g4EZo49"
RAIL_PLACEMENT = "#104=IFCLOCALPLACEMENT(#99,#103);"


def corrupted(tmp_path, name: str, *edits: tuple[str, str], append: str = "") -> str:
    """The sample's STEP text with each (old, new) line replaced and ``append`` added at the
    end of its DATA section, written to ``tmp_path / name``."""
    text = SAMPLE.read_text()
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new, 1)
    if append:
        text = text.replace("ENDSEC;\nEND-ISO-10303-21;", f"{append}\nENDSEC;\nEND-ISO-10303-21;")
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def fv(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "fv_bim.cli", *args], capture_output=True, text=True, timeout=600
    )


def points(model: str, out) -> subprocess.CompletedProcess:
    return fv("points", model, "--element", BOTTOM_RAIL, "--json", str(out))


def check(model: str, out) -> subprocess.CompletedProcess:
    return fv(
        "check",
        model,
        str(CAPTURES / "square_ok.npz"),
        "--obs",
        str(CAPTURES / "square_ok.obs.csv"),
        "--element",
        FRAME,
        "--out",
        str(out),
    )


def assert_refused(result: subprocess.CompletedProcess, out, *expected: str) -> str:
    """Exit 2, one ``error:`` line that is not the unexpected-error handler, no output."""
    lines = [line for line in result.stderr.splitlines() if not line.startswith("warning: ")]
    assert result.returncode == 2, result.stderr
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    assert "unexpected" not in lines[0] and "Traceback" not in result.stderr
    for text in expected:
        assert text in lines[0]
    assert not out.exists()
    assert not [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}")]
    return lines[0]


def both_refused(model: str, tmp_path, *expected: str) -> None:
    assert_refused(points(model, tmp_path / "points.json"), tmp_path / "points.json", *expected)
    assert_refused(check(model, tmp_path / "checked.ifc"), tmp_path / "checked.ifc", *expected)


@pytest.mark.parametrize(
    ("name", "problem"),
    [("cycle", "returns to #104 (a cycle)"), ("deep", "is deeper than 1000 placements")],
)
def test_placement_cycle_or_endless_chain_is_refused(tmp_path, name, problem):
    if name == "cycle":
        model = corrupted(
            tmp_path, "cycle.ifc", (RAIL_PLACEMENT, "#104=IFCLOCALPLACEMENT(#104,#103);")
        )
    else:
        depth = 20_000
        chain = "\n".join(
            f"#{900_000 + i}=IFCLOCALPLACEMENT({f'#{900_000 + i - 1}' if i else '$'},#83);"
            for i in range(depth)
        )
        model = corrupted(
            tmp_path,
            "deep.ifc",
            (RAIL_PLACEMENT, f"#104=IFCLOCALPLACEMENT(#{900_000 + depth - 1},#103);"),
            append=chain,
        )
    both_refused(model, tmp_path, name + ".ifc", BOTTOM_RAIL, "#104 IfcLocalPlacement", problem)


def test_reference_to_an_entity_the_parser_dropped_is_refused(tmp_path):
    model = corrupted(
        tmp_path,
        "dropped.ifc",
        (
            "#21=IFCRECTANGLEPROFILEDEF(.AREA.,$,#20,0.089,0.038);",
            "#21=IFCNOSUCHPROFILE(.AREA.,$,#20,0.089,0.038);",
        ),
    )
    both_refused(
        model, tmp_path, "dropped.ifc", BOTTOM_RAIL, "#25 IfcExtrudedAreaSolid", "SweptArea"
    )
    voided = corrupted(
        tmp_path,
        "void.ifc",
        append="#5001=IFCRELVOIDSELEMENT('3abcabcabcabcabcabcabc',$,$,$,#18,#4999);",
    )
    out = tmp_path / "points.json"
    assert_refused(
        points(voided, out), out, "void.ifc: #5001 IfcRelVoidsElement has no RelatedOpeningElement"
    )


def test_zero_extrusion_direction_is_refused(tmp_path):
    model = corrupted(
        tmp_path, "zero.ifc", ("#24=IFCDIRECTION((0.,0.,1.));", "#24=IFCDIRECTION((0.,0.,0.));")
    )
    both_refused(model, tmp_path, "zero.ifc", BOTTOM_RAIL, "ExtrudedDirection #24 of zero length")


def test_file_without_ifcproject_is_refused_on_opening(tmp_path):
    text = "\n".join(
        line for line in SAMPLE.read_text().splitlines() if not line.startswith("#1=IFCPROJECT(")
    )
    model = tmp_path / "no_project.ifc"
    model.write_text(text + "\n")
    both_refused(str(model), tmp_path, "no_project.ifc: the file has no IfcProject")


def test_ifc4_content_labelled_ifc2x3_is_refused_at_write_back(tmp_path):
    model = corrupted(
        tmp_path, "labelled.ifc", ("FILE_SCHEMA(('IFC4'));", "FILE_SCHEMA(('IFC2X3'));")
    )
    out = tmp_path / "checked.ifc"
    line = assert_refused(check(model, out), out, "labelled.ifc: is labelled IFC2X3")
    assert "IfcPersonAndOrganization" in line and "IfcApplication" in line


@pytest.mark.parametrize("where", ["profile", "placements"])
def test_coordinates_beyond_any_building_are_refused(tmp_path, where):
    if where == "profile":  # 1e308 m: finite, but no weld key or polygon can hold it
        edits = [("#22=IFCCARTESIANPOINT((0.,0.,0.));", "#22=IFCCARTESIANPOINT((1.E308,0.,0.));")]
    else:  # two placements of 1e308 m add up to infinity
        edits = [
            ("#90=IFCCARTESIANPOINT((0.,0.,3.));", "#90=IFCCARTESIANPOINT((0.,0.,1.E308));"),
            ("#95=IFCCARTESIANPOINT((12.,5.,0.));", "#95=IFCCARTESIANPOINT((12.,5.,1.E308));"),
        ]
    model = corrupted(tmp_path, "far.ifc", *edits)
    if where == "profile":
        both_refused(model, tmp_path, "far.ifc", BOTTOM_RAIL, "not finite or farther than 1e+09 m")
    else:  # the storey's placement is refused, for the stakes as for the boards
        both_refused(model, tmp_path, "far.ifc", "#94 IfcLocalPlacement", "not finite")


def test_empty_schema_name_is_refused(tmp_path):
    model = corrupted(tmp_path, "no_schema.ifc", ("FILE_SCHEMA(('IFC4'));", "FILE_SCHEMA((''));"))
    both_refused(model, tmp_path, "no_schema.ifc: the file declares no schema")


def test_check_warns_when_the_written_ifc_repairs_the_plan(tmp_path):
    model = corrupted(
        tmp_path,
        "repaired.ifc",
        (
            "#19=IFCCARTESIANPOINT((0.,0.));",
            "#19=IFCCARTESIANPOINT((0.,0.));\n#19=IFCCARTESIANPOINT((5.,5.));",
        ),
        append="#5000=IFCNOSUCHENTITY('x');\n"
        "#5001=IFCPROPERTYSET('3abcabcabcabcabcabcabc',$,'P',$,(#4999));",
    )
    assert open_model(model).repairs == (
        "1 entity with a repeated id, 1 unknown or malformed entity, 1 reference to an undefined id"
    )
    out = tmp_path / "checked.ifc"
    result = check(model, out)
    assert result.returncode == 0, result.stderr
    warnings = [line for line in result.stderr.splitlines() if "repaired" in line]
    assert warnings == [
        "warning: the new IFC differs from repaired.ifc beyond FV_AsBuiltDeviation: IfcOpenShell "
        "repaired the plan on reading (1 entity with a repeated id, 1 unknown or malformed "
        "entity, 1 reference to an undefined id) and the repair was written."
    ]
    assert out.exists()


def test_clean_sample_is_not_reported_as_repaired():
    assert open_model(SAMPLE).repairs == ""
