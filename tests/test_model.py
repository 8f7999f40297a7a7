"""Opening IFC models: schemas, length units, bad files, and float64 placement chains."""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import ifcopenshell
import ifcopenshell.util.placement
import numpy as np
import pytest
from conftest import SHARED_DATA, shared_data
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from fv_bim.model import (
    MAX_PLACEMENT_DEPTH,
    axis_placement_matrix,
    open_model,
    placement_chain,
    placement_matrix,
)
from fv_vision.errors import ElementError, FvWarning, ModelError

MINIMAL_539 = "ifc/IOSfiles_539--rotated-studs--minimal-reproducible--augmented.ifc"


def write_model(path: Path, *, unit=None, placements=((0.0, 0.0, 0.0),)) -> tuple[Path, str]:
    """A tiny IFC4 model: one IfcMember placed by a chain of translations (project units)."""
    f = ifcopenshell.file(schema="IFC4")
    units = None
    if unit == "MILLIMETRE":
        units = f.createIfcUnitAssignment([f.createIfcSIUnit(None, "LENGTHUNIT", "MILLI", "METRE")])
    elif unit == "FOOT":
        exponents = f.createIfcDimensionalExponents(1, 0, 0, 0, 0, 0, 0)
        metre = f.createIfcSIUnit(None, "LENGTHUNIT", None, "METRE")
        foot = f.createIfcConversionBasedUnit(
            exponents,
            "LENGTHUNIT",
            "foot",
            f.createIfcMeasureWithUnit(f.createIfcLengthMeasure(0.3048), metre),
        )
        units = f.createIfcUnitAssignment([foot])
    f.createIfcProject(ifcopenshell.guid.new(), Name="P", UnitsInContext=units)
    parent = None
    for xyz in placements:
        where = f.createIfcAxis2Placement3D(f.createIfcCartesianPoint(xyz))
        parent = f.createIfcLocalPlacement(parent, where)
    member = f.createIfcMember(ifcopenshell.guid.new(), Name="m", ObjectPlacement=parent)
    f.write(str(path))
    return path, member.GlobalId


@pytest.mark.parametrize(
    ("relative", "schema", "unit_name", "unit_scale"),
    [
        ("ifc/IOSfiles_602--wall--missing-subtraction--augmented.ifc", "IFC2X3", "METRE", 1.0),
        (MINIMAL_539, "IFC4", "MILLIMETRE", 0.001),
        ("ifc/bSI43_wall-elemented-case.ifc", "IFC4X3", "INCH", 0.0254),
    ],
)
def test_real_files_open_with_their_schema_and_unit(relative, schema, unit_name, unit_scale):
    model = open_model(shared_data(relative))
    assert (model.schema, model.unit_name) == (schema, unit_name)
    assert model.unit_scale == pytest.approx(unit_scale, rel=1e-12)


def test_feet_are_read_from_a_conversion_based_unit(tmp_path):
    path, _ = write_model(tmp_path / "feet.ifc", unit="FOOT")
    model = open_model(path)
    assert model.unit_name == "FOOT"
    assert model.unit_scale == pytest.approx(0.3048, rel=1e-12)


def test_a_model_without_length_unit_is_read_in_metres_with_a_warning(tmp_path):
    path, _ = write_model(tmp_path / "nounit.ifc")
    with pytest.warns(FvWarning, match="no length unit.*assumed metres"):
        model = open_model(path)
    assert (model.unit_scale, model.unit_name) == (1.0, "METRE")


def test_a_model_with_a_unit_opens_without_warning(tmp_path):
    path, _ = write_model(tmp_path / "mm.ifc", unit="MILLIMETRE")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert open_model(path).unit_scale == 0.001


def cut_copy(tmp_path: Path) -> Path:
    text = shared_data(MINIMAL_539).read_text()
    path = tmp_path / "cut.ifc"
    path.write_text(text[: len(text) // 2])
    return path


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda tmp: tmp / "absent.ifc", "no such file"),
        (lambda tmp: tmp, "is not a file"),
        (lambda tmp: (tmp / "x.ifc").write_text("hello\n") and tmp / "x.ifc", "is not an IFC file"),
        (cut_copy, "truncated"),
        (
            lambda tmp: (
                (tmp / "rc1.ifc").write_text(
                    shared_data(MINIMAL_539)
                    .read_text()
                    .replace("FILE_SCHEMA(('IFC4'))", "FILE_SCHEMA(('IFC4X3_RC1'))")
                )
                and tmp / "rc1.ifc"
            ),
            "IFC4X3_RC1 is not supported; expected one of IFC2X3, IFC4, IFC4X3",
        ),
    ],
    ids=["missing", "folder", "not-ifc", "truncated", "schema"],
)
def test_bad_files_raise_one_sentence(tmp_path, make, message):
    path = make(tmp_path)
    with pytest.raises(ModelError, match=message) as caught:
        open_model(path)
    text = str(caught.value)
    assert str(path) in text and "\n" not in text and text.endswith(".")


def test_unknown_global_id_is_an_element_error():
    model = open_model(shared_data(MINIMAL_539))
    with pytest.raises(ElementError, match="no element has GlobalId '0000000000000000000000'"):
        model.by_guid("0000000000000000000000")


def all_ifc_files() -> list[Path]:
    return sorted((SHARED_DATA / "ifc").glob("*.ifc"))


@pytest.mark.parametrize("path", all_ifc_files(), ids=lambda p: p.name)
def test_placements_agree_with_ifcopenshell(path):
    """Every product's matrix equals IfcOpenShell's placement (project units) times the unit."""
    model = open_model(path)
    for product in model.file.by_type("IfcProduct"):
        if product.ObjectPlacement is None or not product.ObjectPlacement.is_a("IfcLocalPlacement"):
            continue
        expected = np.array(
            ifcopenshell.util.placement.get_local_placement(product.ObjectPlacement)
        )
        expected[:3, 3] *= model.unit_scale
        got = placement_matrix(model, product)
        assert got.dtype == np.float64 and got.shape == (4, 4)
        np.testing.assert_allclose(got[:3, :3], expected[:3, :3], atol=1e-12)
        np.testing.assert_allclose(got[:3, 3], expected[:3, 3], rtol=1e-15, atol=1e-9)


def test_a_model_1000_km_out_keeps_its_millimetres(tmp_path):
    """Three nested placements in mm, 1,000 km + 0.3 mm + 0.04 mm: exact to 1e-9 m."""
    chain = ((1e9, -2.5e8, 100.0), (0.3, 0.0, 0.0), (0.04, 0.001, 0.0))
    path, guid = write_model(tmp_path / "far.ifc", unit="MILLIMETRE", placements=chain)
    model = open_model(path)
    matrix = placement_matrix(model, model.by_guid(guid))
    np.testing.assert_allclose(
        matrix[:3, 3], [1e6 + 0.00034, -2.5e5 + 1e-6, 0.1], rtol=0, atol=1e-9
    )
    assert len(placement_chain(model.by_guid(guid))) == 3


def test_the_real_large_offset_model_is_placed_over_100_km_out():
    model = open_model(shared_data("ifc/IOSfiles_large_offset.ifc"))
    far = max(
        np.linalg.norm(placement_matrix(model, p)[:3, 3])
        for p in model.file.by_type("IfcProduct")
        if p.ObjectPlacement is not None
    )
    assert far > 1e5


def test_a_product_without_placement_is_at_the_origin(tmp_path):
    path, _ = write_model(tmp_path / "m.ifc")
    with pytest.warns(FvWarning):
        model = open_model(path)
    member = model.file.createIfcMember(ifcopenshell.guid.new())
    np.testing.assert_array_equal(placement_matrix(model, member), np.eye(4))


unit_vectors = st.tuples(*[st.floats(-1, 1, allow_nan=False)] * 3).filter(
    lambda v: math.sqrt(sum(c * c for c in v)) > 0.1
)


@settings(max_examples=60, deadline=None)
@given(axis=unit_vectors, ref=unit_vectors, origin=st.tuples(*[st.floats(-1e9, 1e9)] * 3))
def test_axis_placements_are_right_handed_rotations_along_their_axis(axis, ref, origin):
    f = ifcopenshell.file(schema="IFC4")
    a = np.array(axis) / np.linalg.norm(axis)
    r = np.array(ref) / np.linalg.norm(ref)
    assume(abs(np.dot(a, r)) <= 0.99)  # a reference along the axis gives no x direction
    placement = f.createIfcAxis2Placement3D(
        f.createIfcCartesianPoint(origin), f.createIfcDirection(axis), f.createIfcDirection(ref)
    )
    matrix = axis_placement_matrix(placement, 0.001)
    rotation = matrix[:3, :3]
    np.testing.assert_allclose(rotation.T @ rotation, np.eye(3), atol=1e-12)
    assert np.linalg.det(rotation) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(rotation[:, 2], a, atol=1e-12)
    assert np.dot(rotation[:, 0], r) > 0
    np.testing.assert_allclose(matrix[:3, 3], np.array(origin) * 0.001, rtol=1e-15, atol=1e-12)


def test_placement_cycle_and_endless_chain_are_refused_not_recursed():
    f = ifcopenshell.file(schema="IFC4")
    where = f.createIfcAxis2Placement3D(f.createIfcCartesianPoint((0.0, 0.0, 0.0)))
    looped = f.createIfcLocalPlacement(None, where)
    looped.PlacementRelTo = f.createIfcLocalPlacement(looped, where)
    with pytest.raises(ElementError, match="a cycle"):
        placement_chain(f.createIfcMember(ObjectPlacement=looped))
    deep = None
    for _ in range(MAX_PLACEMENT_DEPTH + 1):
        deep = f.createIfcLocalPlacement(deep, where)
    with pytest.raises(ElementError, match=f"deeper than {MAX_PLACEMENT_DEPTH}"):
        placement_chain(f.createIfcMember(ObjectPlacement=deep))


def test_a_too_deep_chain_is_refused_whichever_element_is_placed_first(tmp_path):
    """Placements are cached as they are composed; the depth guard must not depend on which
    element of a long chain was placed first (one halfway down, then the deepest)."""
    f = ifcopenshell.file(schema="IFC4")
    unit = f.createIfcSIUnit(None, "LENGTHUNIT", None, "METRE")
    f.createIfcProject(ifcopenshell.guid.new(), UnitsInContext=f.createIfcUnitAssignment([unit]))
    where = f.createIfcAxis2Placement3D(f.createIfcCartesianPoint((0.001, 0.0, 0.0)))
    chain, placement = [], None
    for _ in range(MAX_PLACEMENT_DEPTH + 500):
        placement = f.createIfcLocalPlacement(placement, where)
        chain.append(placement)
    halfway = f.createIfcMember(ifcopenshell.guid.new(), ObjectPlacement=chain[599])
    deepest = f.createIfcMember(ifcopenshell.guid.new(), ObjectPlacement=chain[-1])
    f.write(str(tmp_path / "deep.ifc"))
    for first in (None, halfway):
        model = open_model(tmp_path / "deep.ifc")
        if first is not None:
            matrix = placement_matrix(model, model.by_guid(first.GlobalId))
            assert matrix[0, 3] == pytest.approx(0.6)
        with pytest.raises(ElementError, match=f"deeper than {MAX_PLACEMENT_DEPTH}"):
            placement_matrix(model, model.by_guid(deepest.GlobalId))


def test_fast_attribute_readers_read_the_same_index_in_every_schema():
    """fv_bim.attributes reads attributes by index: the index must be the attribute's in
    IFC2X3, IFC4 and IFC4X3, and the reads equal IfcOpenShell's by name on a real file."""
    import ifcopenshell.ifcopenshell_wrapper as wrapper

    from fv_bim import attributes

    for schema in ("IFC2X3", "IFC4", "IFC4X3_ADD2"):
        declarations = wrapper.schema_by_name(schema)
        for entity, name, index, _ in attributes.READERS:
            names = [a.name() for a in declarations.declaration_by_name(entity).all_attributes()]
            assert names.index(name) == index, (schema, entity, name)
    model = open_model(shared_data("ifc/IOSfiles_602--wall--missing-subtraction--augmented.ifc"))
    checked = 0
    for entity, name, _, reader in attributes.READERS:
        for instance in model.file.by_type(entity):
            assert reader(instance) == getattr(instance, name), (name, instance)
            checked += 1
    assert checked > 200
