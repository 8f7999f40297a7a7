"""Write-back of FV_AsBuiltDeviation: typed, in project units, edited not twinned, a new file."""

from __future__ import annotations

import dataclasses
import datetime
import hashlib
import math
import shutil
from pathlib import Path

import ifcopenshell
import ifcopenshell.util.element
import ifcopenshell.util.unit
import ifcopenshell.validate
import numpy as np
import pytest
from conftest import SAMPLE_MODELS, shared_data

from fv_bim.dread import trace_element
from fv_bim.faces import frame_members
from fv_bim.model import open_model
from fv_bim.results import PSET_LENGTHS, PSET_NAME, Deviation, ElementCheck
from fv_bim.writeback import read_deviation, write_deviations
from fv_vision.errors import ElementError, FvError, OutputError

DDS_CAD = "ifc/IOSfiles_539--rotated-studs--minimal-reproducible--augmented.ifc"
WHEN = datetime.datetime(2026, 12, 13, 11, 30, 5, tzinfo=datetime.UTC)


def copy_model(name: str, folder: Path) -> Path:
    """A sample model copied into the test's folder, so tests never write beside the original."""
    source = SAMPLE_MODELS / name if not Path(name).is_absolute() else Path(name)
    target = folder / source.name
    shutil.copyfile(source, target)
    return target


def frame_of(model):
    """The model's frame: its assembly, or the stud wall's IfcWallElementedCase."""
    for ifc_class in ("IfcElementAssembly", "IfcWallElementedCase"):
        found = model.file.by_type(ifc_class)
        if found:
            return found[0]
    raise AssertionError(f"{model.path.name} has no frame")


def element_check(model, element, offset, *, tolerance=0.02, members=()) -> ElementCheck:
    """A check of ``element`` whose measured vertices are its planned ones moved by ``offset``."""
    if element.is_a("IfcMember"):
        planned = trace_element(model, element).points
    else:
        planned = np.vstack([m.planned for m in members])
    measured = planned + np.asarray(offset, np.float64)
    distances = np.linalg.norm(measured - planned, axis=1)
    deviation = Deviation(
        hausdorff=float(distances.max()),
        mean=float(distances.mean()),
        rms=float(np.sqrt(np.mean(distances**2))),
        offset=(measured - planned).mean(axis=0),
        tolerance=tolerance,
        registration_rms=0.0015,
        matched_vertices=len(planned),
        capture_source="square_1m.npz",
        method="FrameVision plane-growing",
        checked_at=WHEN,
        uncertainty=0.004,
    )
    return ElementCheck(
        element.GlobalId,
        element.is_a(),
        element.Name,
        deviation,
        planned=planned,
        measured=measured,
        members=tuple(members),
    )


def frame_check(model, offset, *, member_offset=None, tolerance=0.02) -> ElementCheck:
    """The frame's check with every member measured; one member moved further if asked."""
    frame = frame_of(model)
    members = [m for m in frame_members(model, frame) if m.is_a("IfcMember")]
    checks = []
    for index, member in enumerate(members):
        moved = offset if index or member_offset is None else member_offset
        checks.append(element_check(model, member, moved, tolerance=tolerance))
    return element_check(model, frame, offset, tolerance=tolerance, members=checks)


def pset_of(path: Path, global_id: str) -> dict:
    """The property set's IFC values (typed entities) read from a file on disk."""
    f = ifcopenshell.open(str(path))
    pset = f.by_id(ifcopenshell.util.element.get_pset(f.by_guid(global_id), PSET_NAME)["id"])
    return {prop.Name: prop.NominalValue for prop in pset.HasProperties}, f


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def validation_errors(path: Path, *, express_rules: bool = False) -> list:
    logger = ifcopenshell.validate.json_logger()
    ifcopenshell.validate.validate(str(path), logger, express_rules=express_rules)
    return logger.statements


def test_metre_model_gets_typed_pset_in_metres(tmp_path):
    source = copy_model("square_extrusion.ifc", tmp_path)
    before = digest(source)
    model = open_model(source)
    check = frame_check(model, (0.012, 0.0, 0.0), member_offset=(0.03, 0.0, 0.0))

    out = write_deviations(model, [check], tmp_path / "checked.ifc")

    assert digest(source) == before
    values, f = pset_of(out, check.global_id)
    assert values["HausdorffDistance"].is_a("IfcLengthMeasure")
    assert values["HausdorffDistance"].wrappedValue == pytest.approx(0.012, rel=1e-9)
    assert values["OffsetX"].wrappedValue == pytest.approx(0.012, rel=1e-9)
    assert values["Tolerance"].wrappedValue == pytest.approx(0.02)
    assert values["RegistrationRMS"].wrappedValue == pytest.approx(0.0015)
    assert all(values[name].is_a("IfcLengthMeasure") for name in PSET_LENGTHS)
    assert values["WithinTolerance"].is_a("IfcBoolean") and values["WithinTolerance"].wrappedValue
    assert values["MatchedVertices"].is_a("IfcInteger")
    assert values["MatchedVertices"].wrappedValue == len(check.planned)
    assert values["CaptureSource"].is_a("IfcLabel")
    assert values["Method"].wrappedValue == "FrameVision plane-growing"
    assert values["CheckedAt"].is_a("IfcDateTime")
    assert values["CheckedAt"].wrappedValue == "2026-12-13T11:30:05+00:00"
    moved = check.members[0]
    member_values, _ = pset_of(out, moved.global_id)
    assert member_values["HausdorffDistance"].wrappedValue == pytest.approx(0.03, rel=1e-9)
    assert member_values["WithinTolerance"].wrappedValue is False


def test_millimetre_model_reads_12_for_12_mm(tmp_path):
    model = open_model(copy_model("stud_wall_mm.ifc", tmp_path))
    check = frame_check(model, (0.0, 0.012, 0.0))

    out = write_deviations(model, [check], tmp_path / "checked.ifc")

    values, _ = pset_of(out, check.global_id)
    assert values["HausdorffDistance"].wrappedValue == 12.0
    assert values["DeviationUncertainty"].wrappedValue == pytest.approx(4.0)
    assert values["OffsetY"].wrappedValue == 12.0
    assert values["Tolerance"].wrappedValue == 20.0
    assert values["RegistrationRMS"].wrappedValue == 1.5
    back = read_deviation(open_model(out), check.global_id)
    assert back["HausdorffDistance"] == 0.012 and back["Tolerance"] == 0.02
    expected = check.deviation.to_json() | {"CheckedAt": "2026-12-13T11:30:05+00:00"}
    expected = {name: value for name, value in expected.items() if value is not None}
    assert back.keys() == expected.keys()
    assert back == {name: pytest.approx(value) for name, value in expected.items()}


def test_an_unknown_uncertainty_is_left_out_not_guessed(tmp_path):
    # A registration read from a transform JSON without its covariance gives no band.
    model = open_model(copy_model("square_extrusion.ifc", tmp_path))
    check = frame_check(model, (0.012, 0.0, 0.0))
    unknown = dataclasses.replace(check.deviation, uncertainty=float("nan"))
    out = write_deviations(
        model, [dataclasses.replace(check, deviation=unknown)], tmp_path / "o.ifc"
    )
    values, _ = pset_of(out, check.global_id)
    assert "DeviationUncertainty" not in values
    assert values["Verdict"].wrappedValue == "PASS"


def test_second_check_on_the_output_edits_the_same_pset(tmp_path):
    model = open_model(copy_model("square_extrusion.ifc", tmp_path))
    first = write_deviations(model, [frame_check(model, (0.005, 0.0, 0.0))], tmp_path / "first.ifc")
    first_bytes = digest(first)

    again = open_model(first)
    second_check = frame_check(again, (0.0, 0.0, 0.031))
    second = write_deviations(again, [second_check], tmp_path / "second.ifc", inputs=(first,))

    assert digest(first) == first_bytes
    f = ifcopenshell.open(str(second))
    checked = 1 + len(second_check.members)
    named = [p for p in f.by_type("IfcPropertySet") if p.Name == PSET_NAME]
    assert len(named) == checked
    assert len([p for p in f.by_type("IfcPropertySingleValue") if p.Name == "OffsetZ"]) == checked
    frame = f.by_guid(second_check.global_id)
    on_frame = [
        r.RelatingPropertyDefinition
        for r in frame.IsDefinedBy
        if r.is_a("IfcRelDefinesByProperties") and r.RelatingPropertyDefinition.Name == PSET_NAME
    ]
    assert len(on_frame) == 1
    values = read_deviation(open_model(second), second_check.global_id)
    assert values["OffsetZ"] == pytest.approx(0.031) and values["OffsetX"] == pytest.approx(0.0)
    assert values["WithinTolerance"] is False


def test_output_in_missing_folder_writes_nothing_and_leaves_the_model(tmp_path):
    model = open_model(copy_model("square_extrusion.ifc", tmp_path))
    check = frame_check(model, (0.01, 0.0, 0.0))
    listing = sorted(tmp_path.iterdir())

    with pytest.raises(OutputError, match="does not exist"):
        write_deviations(model, [check], tmp_path / "missing" / "checked.ifc")

    assert sorted(tmp_path.iterdir()) == listing
    assert read_deviation(model, check.global_id) is None


@pytest.mark.parametrize("target", ["model", "input", "suffix"])
def test_refuses_to_overwrite_inputs_and_non_ifc_paths(tmp_path, target):
    source = copy_model("square_extrusion.ifc", tmp_path)
    stakes = copy_model("square_extrusion_stakes.csv", tmp_path)
    model = open_model(source)
    check = frame_check(model, (0.01, 0.0, 0.0))
    out = {"model": source, "input": stakes, "suffix": tmp_path / "checked.ifczip"}[target]
    before = {p.name: digest(p) for p in tmp_path.iterdir()}

    with pytest.raises(OutputError):
        write_deviations(model, [check], out, inputs=(stakes,))

    assert {p.name: digest(p) for p in tmp_path.iterdir()} == before
    assert read_deviation(model, check.global_id) is None


def test_unknown_or_repeated_elements_are_refused_before_any_edit(tmp_path):
    model = open_model(copy_model("square_extrusion.ifc", tmp_path))
    check = frame_check(model, (0.01, 0.0, 0.0))
    stranger = ElementCheck(
        "0000000000000000000000",
        "IfcMember",
        None,
        check.deviation,
        planned=check.planned,
        measured=check.measured,
    )

    with pytest.raises(ElementError, match="0000000000000000000000"):
        write_deviations(model, [check, stranger], tmp_path / "a.ifc")
    with pytest.raises(FvError, match="checked twice"):
        write_deviations(model, [check, check.members[0]], tmp_path / "b.ifc")
    with pytest.raises(FvError, match="no element checks"):
        write_deviations(model, [], tmp_path / "c.ifc")

    assert read_deviation(model, check.global_id) is None
    assert not any(tmp_path.glob("?.ifc"))


def test_output_passes_validation_including_express_rules(tmp_path):
    model = open_model(copy_model("stud_wall_mm.ifc", tmp_path))
    out = write_deviations(model, [frame_check(model, (0.004, 0.0, -0.002))], tmp_path / "c.ifc")

    assert validation_errors(out, express_rules=True) == []


def test_ifc2x3_sample_uses_a_label_for_the_time_and_validates(tmp_path):
    model = open_model(copy_model("square_extrusion_ifc2x3.ifc", tmp_path))
    check = frame_check(model, (0.0, 0.0, 0.025))

    out = write_deviations(model, [check], tmp_path / "checked.ifc")

    values, f = pset_of(out, check.global_id)
    assert f.schema == "IFC2X3"
    assert values["CheckedAt"].is_a("IfcLabel")
    assert values["CheckedAt"].wrappedValue == "2026-12-13T11:30:05+00:00"
    assert values["HausdorffDistance"].is_a("IfcLengthMeasure")
    assert values["WithinTolerance"].wrappedValue is False
    assert validation_errors(out) == []


def test_dds_cad_frame_in_millimetres(tmp_path):
    source = copy_model(str(shared_data(DDS_CAD)), tmp_path)
    model = open_model(source)
    check = frame_check(model, (0.008, -0.004, 0.0))

    out = write_deviations(model, [check], tmp_path / "checked.ifc")

    assert len(check.members) == 12
    reopened = open_model(out)
    for checked in (check, *check.members):
        values = read_deviation(reopened, checked.global_id)
        assert values["OffsetX"] == pytest.approx(0.008) and values["OffsetY"] == pytest.approx(
            -0.004
        )
    values, _ = pset_of(out, check.global_id)
    assert values["OffsetX"].wrappedValue == pytest.approx(8.0)
    # The export itself breaks schema rules (unset mandatory attributes); add none.
    known = {(e["message"], str(e["instance"])) for e in validation_errors(source)}
    assert known
    assert [
        e for e in validation_errors(out) if (e["message"], str(e["instance"])) not in known
    ] == []


def test_read_deviation_of_an_unchecked_element_is_none(tmp_path):
    model = open_model(SAMPLE_MODELS / "square_extrusion.ifc")
    assert read_deviation(model, frame_of(model).GlobalId) is None
    with pytest.raises(ElementError):
        read_deviation(model, "0000000000000000000000")


def test_validation_logger_would_catch_a_broken_file(tmp_path):
    """The validation helper is not vacuous: a property set with no properties is invalid."""
    source = copy_model("square_extrusion.ifc", tmp_path)
    f = ifcopenshell.open(str(source))
    f.createIfcPropertySet(ifcopenshell.guid.new(), None, PSET_NAME, None, [])
    f.write(str(tmp_path / "broken.ifc"))
    assert validation_errors(tmp_path / "broken.ifc") != []


def test_verdict_coverage_and_counts_are_typed_and_an_unmeasured_element_gets_no_figures(
    tmp_path,
):
    import dataclasses
    import math

    from fv_bim.deviation import measure_deviation

    model = open_model(copy_model("square_extrusion.ifc", tmp_path))
    check = frame_check(model, (0.004, 0.0, 0.0))
    write_deviations(model, [check], tmp_path / "first.ifc")
    written = ifcopenshell.open(str(tmp_path / "first.ifc"))
    props = {
        p.Name: p.NominalValue
        for p in written.by_guid(check.global_id)
        .IsDefinedBy[0]
        .RelatingPropertyDefinition.HasProperties
    }
    assert props["Verdict"].is_a("IfcLabel") and props["Verdict"].wrappedValue == "PASS"
    assert (
        props["Coverage"].is_a("IfcNormalisedRatioMeasure") and props["Coverage"].wrappedValue == 1
    )
    assert props["PlannedVertices"].is_a("IfcInteger")

    # The same element checked again from a capture that does not see it: its earlier
    # figures are taken out, not left standing beside NOT_MEASURED.
    unseen = measure_deviation(
        np.zeros((0, 3)),
        np.zeros((0, 3)),
        tolerance=0.02,
        registration_rms=0.0015,
        capture_source="later.npz",
        checked_at=WHEN,
        planned_vertices=len(check.planned),
        reason="out of view",
    )
    assert math.isnan(unseen.hausdorff) and unseen.verdict == "NOT_MEASURED"
    again = dataclasses.replace(check, deviation=unseen, members=())
    model = open_model(tmp_path / "first.ifc")
    write_deviations(model, [again], tmp_path / "second.ifc")
    values = read_deviation(open_model(tmp_path / "second.ifc"), check.global_id)
    assert values["Verdict"] == "NOT_MEASURED" and values["WithinTolerance"] is False
    assert values["MatchedVertices"] == 0 and values["PlannedVertices"] == len(check.planned)
    assert "HausdorffDistance" not in values and "OffsetX" not in values
    assert values["Tolerance"] == pytest.approx(0.02)


def test_hausdorff_is_over_the_matched_vertices_only():
    from fv_bim.deviation import measure_deviation

    planned = np.array([[0, 0, 0], [1, 0, 0], [1, 0, 1], [0, 0, 1.0]])
    measured = planned[:3] + [0.003, 0.0, 0.0]  # the fourth corner is not seen
    dev = measure_deviation(
        measured,
        planned[:3],
        tolerance=0.02,
        registration_rms=0.001,
        capture_source="scan.npz",
        checked_at=WHEN,
        planned_vertices=4,
    )
    assert dev.hausdorff == pytest.approx(0.003) and dev.verdict == "PASS"
    assert (dev.matched_vertices, dev.planned_vertices, dev.coverage) == (3, 4, 0.75)


# --- what a coordinator reads: own axes, the turn, descriptions, 0.1 mm, the capture's hash --


@pytest.fixture(scope="module")
def checked_samples():
    """The stud wall turned 2° and the rectangle whose stud is 25 mm off, checked as fv check
    does (stakes found by their markers), their property sets read back from the new IFCs."""
    from fv_bim.check import check_files

    out = {}
    folder = Path(__import__("tempfile").mkdtemp(prefix="fv-wb-"))
    for name, model_name, element in (
        ("stud_wall_rotated_2deg", "stud_wall_mm.ifc", "3zMXg0jFrK8ARQvKAY0Kx4"),
        ("rectangle_stud_25mm", "rectangle_extrusion.ifc", "0phgXNje1PWPPAgyrtMffC"),
    ):
        capture = SAMPLE_MODELS / "captures" / f"{name}.npz"
        model, run = check_files(SAMPLE_MODELS / model_name, capture, elements=[element])
        path = write_deviations(model, run.elements, folder / f"{name}.ifc")
        out[name] = (run, path, capture)
    return out


def psets_by_name(path: Path) -> dict:
    """Member or element name → {property name: IfcPropertySingleValue}."""
    f = ifcopenshell.open(str(path))
    found = {}
    for pset in f.by_type("IfcPropertySet"):
        if pset.Name == PSET_NAME:
            (rel,) = pset.DefinesOccurrence if hasattr(pset, "DefinesOccurrence") else (None,)
            element = rel.RelatedObjects[0]
            found[element.Name] = {prop.Name: prop for prop in pset.HasProperties}
    return found, f


def test_the_turned_stud_wall_reads_its_2_degrees_in_the_project_angle_unit(checked_samples):
    run, path, _ = checked_samples["stud_wall_rotated_2deg"]
    psets, f = psets_by_name(path)
    panel = psets["stud_wall panel"]
    turn = panel["RotationInPlane"].NominalValue
    # The sample assigns no angle unit: IFC's default, radians.
    assert turn.is_a("IfcPlaneAngleMeasure")
    assert abs(turn.wrappedValue) == pytest.approx(math.radians(2.0), abs=math.radians(0.15))
    assert "radians" in panel["RotationInPlane"].Description
    for member in run.elements[0].members:
        value = psets[member.name]["RotationInPlane"].NominalValue.wrappedValue
        assert value == pytest.approx(turn.wrappedValue, abs=math.radians(0.3)), member.name


def test_the_moved_stud_reads_25_mm_across_itself_not_x_and_y(checked_samples):
    _, path, _ = checked_samples["rectangle_stud_25mm"]
    psets, _ = psets_by_name(path)
    stud = {name: prop.NominalValue for name, prop in psets["stud 2"].items()}
    assert all(stud[n].is_a("IfcLengthMeasure") for n in ("OffsetAlong", "OffsetAcross"))
    # Metres model: the stud was built 25 mm off its layout, along the rails.
    assert abs(stud["OffsetAcross"].wrappedValue) == pytest.approx(0.025, abs=0.004)
    assert abs(stud["OffsetAlong"].wrappedValue) < 0.003
    assert abs(stud["OffsetNormal"].wrappedValue) < 0.003
    # In the project's axes the same shift is spread over x and y (the frame is turned).
    assert min(abs(stud["OffsetX"].wrappedValue), abs(stud["OffsetY"].wrappedValue)) > 0.005


@pytest.mark.parametrize("sample", ["stud_wall_rotated_2deg", "rectangle_stud_25mm"])
def test_every_property_has_a_description_and_figures_end_at_a_tenth_of_a_mm(
    checked_samples, sample
):
    run, path, _ = checked_samples[sample]
    psets, f = psets_by_name(path)
    unit = ifcopenshell.util.unit.calculate_unit_scale(f)
    for name, props in psets.items():
        for prop in props.values():
            assert prop.Description and prop.Description.endswith("."), (name, prop.Name)
            value = prop.NominalValue
            if value.is_a("IfcLengthMeasure"):
                tenths = value.wrappedValue * unit / 1e-4
                assert tenths == pytest.approx(round(tenths), abs=1e-6), (name, prop.Name)
        assert "millimetres" in props["Tolerance"].Description or unit == 1.0
    expected = {c.name: c.deviation.verdict for c in run.all_checks}
    assert {n: p["Verdict"].NominalValue.wrappedValue for n, p in psets.items()} == expected


def test_capture_source_is_the_file_name_and_the_sha256_of_its_bytes(checked_samples):
    _, path, capture = checked_samples["rectangle_stud_25mm"]
    psets, _ = psets_by_name(path)
    expected = f"{capture.name} sha256:{digest(capture)}"
    assert {p["CaptureSource"].NominalValue.wrappedValue for p in psets.values()} == {expected}


@pytest.mark.parametrize("shift", [0.02004, 0.019996, 0.02])
def test_rounding_never_changes_the_verdict_nor_contradicts_it(tmp_path, shift):
    model = open_model(copy_model("stud_wall_mm.ifc", tmp_path))
    check = frame_check(model, (shift, 0.0, 0.0))  # about 20 mm against 20 mm
    out = write_deviations(model, [check], tmp_path / "c.ifc")
    values, _ = pset_of(out, check.global_id)
    within = values["WithinTolerance"].wrappedValue
    assert within is (check.deviation.hausdorff <= check.deviation.tolerance)
    # A reader who recomputes WithinTolerance from the written figures gets the same answer.
    hausdorff, tolerance = (
        values["HausdorffDistance"].wrappedValue,
        values["Tolerance"].wrappedValue,
    )
    assert (hausdorff <= tolerance) is within
    assert hausdorff == pytest.approx(1000 * check.deviation.hausdorff, abs=0.1 + 1e-9)


def test_degrees_and_inches_of_a_real_export_and_no_stale_turn_after_a_second_check(tmp_path):
    # bSI's elemented wall case: inches and a conversion-based degree.
    source = copy_model(str(shared_data("ifc/bSI43_wall-elemented-case.ifc")), tmp_path)
    model = open_model(source)
    wall = frame_of(model)
    turned = Deviation(
        0.0123456,
        0.01,
        0.01,
        np.array([0.01, 0.0, 0.0]),
        0.02,
        0.0015,
        4,
        "scan.npz",
        "FrameVision",
        WHEN,
        offset_local=np.array([0.0254, -0.00127, 0.0]),
        rotation_in_plane=math.radians(2.0),
    )
    check = ElementCheck(
        wall.GlobalId, wall.is_a(), wall.Name, turned, np.zeros((4, 3)), np.zeros((4, 3))
    )
    first = write_deviations(model, [check], tmp_path / "first.ifc")
    values, _ = pset_of(first, wall.GlobalId)
    assert values["RotationInPlane"].wrappedValue == pytest.approx(2.0, abs=1e-9)
    assert values["OffsetAlong"].wrappedValue == pytest.approx(1.0, abs=1e-9)
    assert values["OffsetAcross"].wrappedValue == pytest.approx(-0.05, abs=1e-9)
    assert values["HausdorffDistance"].wrappedValue == pytest.approx(
        0.486, abs=1e-9
    )  # 0.001 in resolves 0.1 mm
    back = read_deviation(open_model(first), wall.GlobalId)
    assert back["RotationInPlane"] == pytest.approx(math.radians(2.0), abs=1e-9)

    again = open_model(first)
    plain = dataclasses.replace(turned, offset_local=None, rotation_in_plane=None)
    second = write_deviations(
        again,
        [dataclasses.replace(check, deviation=plain)],
        tmp_path / "second.ifc",
        inputs=(first,),
    )
    values, _ = pset_of(second, wall.GlobalId)
    assert "RotationInPlane" not in values and "OffsetAlong" not in values
    assert values["HausdorffDistance"].wrappedValue == pytest.approx(
        0.486, abs=1e-9
    )  # 0.001 in resolves 0.1 mm
