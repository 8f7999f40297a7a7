"""The sample plan models: regenerated as committed, valid IFC, placed and staked as documented."""

from __future__ import annotations

import csv
import re

import ifcopenshell
import ifcopenshell.geom
import ifcopenshell.validate
import numpy as np
import pytest
from conftest import SAMPLE_MODELS

from fv_bim.georef import stake_markers_from_model
from fv_bim.model import open_model, placement_matrix
from fv_samples import make_samples

MODELS = {spec.stem: spec for spec in make_samples.MODELS}


# A number in a STEP or CSV line: compared by value, since the last bit of a coordinate
# depends on the CPU's BLAS kernel (-0.08900000000000008 on one, -0.0890000000000001 on another).
NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")


def _same_text_and_numbers(written: str, committed: str, name: str) -> None:
    written_lines, committed_lines = written.splitlines(), committed.splitlines()
    assert len(written_lines) == len(committed_lines), name
    for number, (a, b) in enumerate(zip(written_lines, committed_lines, strict=True), start=1):
        assert NUMBER.sub("#", a) == NUMBER.sub("#", b), f"{name} line {number}"
        np.testing.assert_allclose(
            [float(x) for x in NUMBER.findall(a)],
            [float(x) for x in NUMBER.findall(b)],
            rtol=1e-12,
            atol=1e-12,
            err_msg=f"{name} line {number}",
        )


def test_regenerating_reproduces_the_committed_files(tmp_path):
    written = make_samples.write_samples(tmp_path, validate=False)
    assert len(written) == 2 * len(MODELS) + 1
    for path in written:
        committed = (SAMPLE_MODELS / path.name).read_text(encoding="utf-8")
        _same_text_and_numbers(path.read_text(encoding="utf-8"), committed, path.name)


def test_a_changed_coordinate_is_found():
    committed = (SAMPLE_MODELS / "square_extrusion.ifc").read_text(encoding="utf-8")
    moved = committed.replace("IFCCARTESIANPOINT((0.,", "IFCCARTESIANPOINT((0.001,", 1)
    assert moved != committed
    with pytest.raises(AssertionError):
        _same_text_and_numbers(moved, committed, "square_extrusion.ifc")


def test_the_script_lists_the_files_the_brief_names():
    assert set(MODELS) == {
        "square_brep",
        "square_extrusion",
        "rectangle_brep",
        "rectangle_extrusion",
        "pentagon_brep",
        "pentagon_extrusion",
        "square_extrusion_ifc2x3",
        "stud_wall_mm",
    }


@pytest.mark.parametrize("stem", sorted(MODELS))
def test_every_sample_is_valid_ifc(stem):
    logger = ifcopenshell.validate.json_logger()
    ifcopenshell.validate.validate(ifcopenshell.open(str(SAMPLE_MODELS / f"{stem}.ifc")), logger)
    assert [s for s in logger.statements if s["level"] in ("error", "critical")] == []


def test_a_sample_passes_the_express_rules_too():
    # make_samples.py checks every model against the EXPRESS rules before writing; they
    # take seconds a model, so the suite checks the smallest one.
    stem = "square_extrusion_ifc2x3"
    model = ifcopenshell.open(str(SAMPLE_MODELS / f"{stem}.ifc"))
    assert make_samples.validate_model(model) == []


@pytest.mark.parametrize("stem", sorted(MODELS))
def test_schema_unit_and_container_are_as_listed(stem):
    spec = MODELS[stem]
    model = open_model(SAMPLE_MODELS / f"{stem}.ifc")
    assert model.schema == spec.schema
    assert model.unit_name == spec.unit
    (container,) = model.file.by_type(spec.container)
    assert container.GlobalId == make_samples.guid_for(stem, "assembly")
    assert f"`{container.GlobalId}`" in (SAMPLE_MODELS / "README.md").read_text()
    parts = [m for rel in container.IsDecomposedBy for m in rel.RelatedObjects]
    assert len(parts) == len(spec.frame.members) and all(p.is_a("IfcMember") for p in parts)


def test_stud_wall_members_are_plates_and_studs_in_millimetres():
    model = open_model(SAMPLE_MODELS / "stud_wall_mm.ifc")
    kinds = sorted(m.PredefinedType for m in model.file.by_type("IfcMember"))
    assert kinds == ["PLATE", "PLATE", "STUD", "STUD", "STUD", "STUD"]
    assert model.unit_scale == pytest.approx(0.001)


@pytest.mark.parametrize("stem", sorted(MODELS))
def test_geometry_fills_the_frame_box_at_the_documented_placement(stem):
    spec = MODELS[stem]
    settings = ifcopenshell.geom.settings()
    settings.set("use-world-coords", True)
    model = ifcopenshell.open(str(SAMPLE_MODELS / f"{stem}.ifc"))
    verts = np.vstack(
        [
            np.asarray(ifcopenshell.geom.create_shape(settings, m).geometry.verts).reshape(-1, 3)
            for m in model.by_type("IfcMember")
        ]
    )
    to_frame = np.linalg.inv(make_samples.frame_to_project())
    local = verts @ to_frame[:3, :3].T + to_frame[:3, 3]
    depth = 0.089 if stem == "stud_wall_mm" else 0.038
    np.testing.assert_allclose(local.min(axis=0), [0, 0, 0], atol=1e-9)
    np.testing.assert_allclose(
        local.max(axis=0), [spec.frame.width, depth, spec.frame.height], atol=1e-9
    )


@pytest.mark.parametrize("stem", sorted(MODELS))
def test_stakes_csv_matches_the_ifc_annotations_and_surrounds_the_frame(stem):
    with open(SAMPLE_MODELS / f"{stem}_stakes.csv", newline="") as stream:
        rows = list(csv.DictReader(stream))
    assert list(rows[0]) == ["name", "x", "y", "z", "marker"]
    csv_points = {r["name"]: np.array([float(r[k]) for k in "xyz"]) for r in rows}
    model = open_model(SAMPLE_MODELS / f"{stem}.ifc")
    # The same AprilTag ids in the CSV's marker column and on the annotations.
    csv_markers = {r["name"]: int(r["marker"]) for r in rows if r["marker"]}
    assert stake_markers_from_model(model) == csv_markers and len(csv_markers) >= 3
    stakes = [a for a in model.file.by_type("IfcAnnotation") if a.ObjectType == "Stake"]
    assert sorted(a.Name for a in stakes) == sorted(csv_points) and len(stakes) >= 4
    for stake in stakes:
        (item,) = stake.Representation.Representations[0].Items
        assert item.is_a("IfcCartesianPoint")
        where = placement_matrix(model, stake) @ [
            *np.asarray(item.Coordinates) * model.unit_scale,
            1,
        ]
        np.testing.assert_allclose(where[:3], csv_points[stake.Name], atol=1e-6)
    points = np.array(list(csv_points.values()))
    spread = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    assert spread[-1] > 0.1, "stakes must not be coplanar"
    to_frame = np.linalg.inv(make_samples.frame_to_project())
    local = points @ to_frame[:3, :3].T + to_frame[:3, 3]
    assert local[:, 1].min() < 0 < local[:, 1].max()
    assert local[:, 0].min() < 0 and local[:, 0].max() > MODELS[stem].frame.width


def test_script_examples_run():
    import doctest

    assert doctest.testmod(make_samples).failed == 0
