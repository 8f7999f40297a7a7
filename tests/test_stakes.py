"""Stakes and observations: CSVs, model annotations, map coordinates, pixels deprojected."""

from __future__ import annotations

import math
import warnings

import ifcopenshell
import ifcopenshell.util.geolocation as geolocation
import numpy as np
import pytest
from conftest import SAMPLE_MODELS, shared_data

from fv_bim.georef import MapConversion, map_conversion, stakes_from_model
from fv_bim.model import open_model
from fv_bim.stakes import (
    MAX_STAKE_COORDINATE,
    Observations,
    StakeSighting,
    depth_noise_share,
    observe,
    read_observations,
    read_stake_markers,
    read_stakes,
    sightings,
)
from fv_vision.camera import D455
from fv_vision.capture import Capture
from fv_vision.errors import FvWarning, ModelError, StakeError
from fv_vision.filters import filter_capture
from fv_vision.sim import d455_intrinsics, paper_frame, pose_facing, simulate_capture

BONSAI = "ifc/IOS_bonsai-test_geolocation-mapconversion-angle.ifc"
UTM = "ifc/bSI43_geographic-referencing-utm.ifc"


def write(path, text: str):
    path.write_text(text)
    return path


# ----------------------------------------------------------------------------- stakes CSV


def test_stakes_are_read_in_file_order_as_metres(tmp_path):
    path = write(tmp_path / "s.csv", "Name, X ,y,z,note\nB,1,2,3,peg\n\nA,-0.5,1e-3,4.25,nail\n")
    stakes = read_stakes(path)
    assert list(stakes) == ["B", "A"]
    assert stakes["A"].dtype == np.float64 and stakes["A"].tolist() == [-0.5, 0.001, 4.25]


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("name,x,y\nS1,1,2\n", r"line 1: the header has no z; expected name,x,y,z"),
        ("\n\nname,y,z\nS1,1,2\n", r"line 3: the header has no x; expected name,x,y,z"),
        ("name,x,y,z\nS1,1,2,3\nS2,1,two,3\n", r"line 3: field y of stake 'S2' is 'two'"),
        ("name,x,y,z\nS1,1,2,nan\n", r"line 2: field z of stake 'S1' is 'nan'"),
        ("name,x,y,z\nS1,1,2\n", r"line 2: field z of stake 'S1' is ''"),
        ("name,x,y,z\nS1,1,2,3\n,1,2,3\n", r"line 3: the stake has no name"),
        ("name,x,y,z\nS1,1,2,3\nS1,1,2,4\n", r"line 3: stake 'S1' appears twice \(also line 2\)"),
        ("", r"the file is empty"),
        ("name,x,y,z\n", r"has a header but no rows"),
    ],
)
def test_a_bad_stakes_file_is_refused_naming_the_line_and_field(tmp_path, text, expected):
    path = write(tmp_path / "s.csv", text)
    with pytest.raises(StakeError, match=expected) as caught:
        read_stakes(path)
    assert str(caught.value).startswith(str(path)) and "\n" not in str(caught.value)


@pytest.mark.parametrize("value", ["1e308", "-2e10", "1e11"])
def test_a_coordinate_no_survey_can_have_is_refused_naming_the_line_and_field(tmp_path, value):
    # 1e308 once reached the registration, which called the stakes "on one line".
    path = write(tmp_path / "s.csv", f"name,x,y,z\nS1,1,2,3\nS2,4,{value},6\nS3,0,1,2\n")
    with pytest.raises(StakeError) as caught:
        read_stakes(path)
    message = str(caught.value)
    assert message.startswith(f"{path} line 3: field y of stake 'S2' is {value},")
    assert "no plausible coordinate" in message and "\n" not in message


def test_the_largest_plausible_coordinate_is_kept(tmp_path):
    # A UTM northing in a millimetre map unit is near the limit and still a coordinate.
    northing = f"{MAX_STAKE_COORDINATE:.1f}"
    path = write(tmp_path / "s.csv", f"name,x,y,z\nS1,500000000.0,{northing},3\n")
    assert read_stakes(path)["S1"][1] == MAX_STAKE_COORDINATE


def test_the_marker_column_gives_each_stakes_apriltag_id_and_read_stakes_ignores_it(tmp_path):
    path = write(tmp_path / "s.csv", "name,x,y,z,Marker\nS1,0,0,0, 7\nS2,1,0,0,\nS3,0,1,0,586\n")
    assert read_stake_markers(path) == {"S1": 7, "S3": 586}
    assert list(read_stakes(path)) == ["S1", "S2", "S3"]
    plain = write(tmp_path / "plain.csv", "name,x,y,z\nS1,0,0,0\n")
    assert read_stake_markers(plain) == {}


@pytest.mark.parametrize("marker", ["7.5", "-1", "x", "587", "1e2"])
def test_a_marker_that_is_no_apriltag_id_is_refused_naming_the_line(tmp_path, marker):
    path = write(tmp_path / "s.csv", f"name,x,y,z,marker\nS1,0,0,0,3\nS2,1,0,0,{marker}\n")
    with pytest.raises(StakeError) as caught:
        read_stake_markers(path)
    message = str(caught.value)
    assert message.startswith(f"{path} line 3: field marker of stake 'S2' is '{marker}'")
    assert "AprilTag 36h11 id" in message and "\n" not in message


def test_a_marker_on_two_stakes_is_refused_naming_both_lines_and_the_id(tmp_path):
    path = write(tmp_path / "s.csv", "name,x,y,z,marker\nS1,0,0,0,12\n\nS2,1,0,0,4\nS3,0,1,0,12\n")
    with pytest.raises(StakeError) as caught:
        read_stake_markers(path)
    assert str(caught.value) == (
        f"{path}: marker 12 is on stake 'S1' (line 2) and on stake 'S3' (line 5); expected "
        "each AprilTag id on one stake."
    )


def test_a_missing_stakes_file_and_an_unknown_crs_are_refused(tmp_path):
    with pytest.raises(StakeError, match="no such file; expected a CSV with header name,x,y,z"):
        read_stakes(tmp_path / "none.csv")
    path = write(tmp_path / "s.csv", "name,x,y,z\nS1,1,2,3\n")
    with pytest.raises(StakeError, match="crs 'wgs84' is not one of project, map"):
        read_stakes(path, crs="wgs84")
    with pytest.raises(StakeError, match="map coordinates need the model"):
        read_stakes(path, crs="map")


# ----------------------------------------------------------------------------- the model


@pytest.mark.parametrize("model", sorted(p.name for p in SAMPLE_MODELS.glob("*.ifc")))
def test_the_models_stake_annotations_equal_its_stakes_csv(model):
    opened = open_model(SAMPLE_MODELS / model)
    from_model = stakes_from_model(opened)
    from_csv = read_stakes(SAMPLE_MODELS / model.replace(".ifc", "_stakes.csv"))
    assert list(from_model) == list(from_csv) and len(from_model) >= 4
    for name, point in from_csv.items():  # the CSV has micrometres
        assert np.abs(from_model[name] - point).max() < 1e-6


def test_a_model_without_stakes_says_so():
    model = open_model(shared_data(UTM))
    with pytest.raises(StakeError, match="has no stakes; expected IfcAnnotations with ObjectType"):
        stakes_from_model(model)


# ----------------------------------------------------------------------------- map coordinates


def test_bonsai_map_stakes_go_to_the_project_and_back():
    model = open_model(shared_data(BONSAI))
    conversion = map_conversion(model)
    assert conversion.map_unit == 0.001  # no MapUnit: the project's millimetres
    points = np.array([[0.0, 0.0, 0.0], [12.3, -4.5, 3.2], [1000.0, 2000.0, -5.0]])
    assert np.abs(conversion.to_project(conversion.to_map(points)) - points).max() < 1e-9


def test_bonsai_map_stakes_agree_with_ifcopenshell(tmp_path):
    model = open_model(shared_data(BONSAI))
    enh = (15432.1, -876.5, 2500.0)  # map millimetres
    expected = np.array(geolocation.auto_enh2xyz(model.file, *enh)) * model.unit_scale
    path = write(tmp_path / "map.csv", "name,x,y,z\nS1,{},{},{}\n".format(*enh))
    stakes = read_stakes(path, crs="map", model=model)
    assert np.abs(stakes["S1"] - expected).max() < 1e-9
    # By hand: 432.1 mm east and 876.5 mm south of the origin, x axis 30° clockwise of east.
    east, north = 0.4321, -0.8765
    angle = -math.radians(30)
    by_hand = [
        east * math.cos(angle) + north * math.sin(angle),
        -east * math.sin(angle) + north * math.cos(angle),
        2.5,
    ]
    assert np.abs(stakes["S1"] - by_hand).max() < 1e-9


def test_utm_map_stakes_in_a_millimetre_project_go_to_the_project_and_back():
    model = open_model(shared_data(UTM))
    assert model.unit_name == "MILLIMETRE"
    with pytest.warns(FvWarning, match="Scale is 1000, the inverse of the ratio"):
        conversion = map_conversion(model)
    assert conversion.scale == pytest.approx(0.001) and conversion.map_unit == 1.0
    points = np.array([[0.0, 0.0, 0.0], [25.0, -3.0, 1.5]])
    assert np.abs(conversion.to_project(conversion.to_map(points)) - points).max() < 1e-9


def test_utm_map_stakes_agree_with_ifcopenshell_given_the_millimetre_rule():
    model = open_model(shared_data(UTM))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FvWarning)
        conversion = map_conversion(model)
    # The project origin is the map conversion's origin, whatever the scale.
    origin = geolocation.auto_xyz2enh(model.file, 0.0, 0.0, 0.0)
    assert np.abs(conversion.to_map(np.zeros(3)) - origin).max() < 1e-9
    # A point 10 m along project x, through IfcOpenShell's formula with the file's parameters
    # except the scale: 0.001 m per mm.
    params = geolocation.get_helmert_transformation_parameters(model.file)
    expected = geolocation.xyz2enh(
        10_000.0, 2_000.0, 500.0, params.e, params.n, params.h, params.xaa, params.xao, 0.001
    )
    assert np.abs(conversion.to_map(np.array([10.0, 2.0, 0.5])) - expected).max() < 1e-6
    # Metres along the map equal metres in the project: the x axis points to (0.27, 0.96).
    moved = conversion.to_map(np.array([10.0, 0.0, 0.0])) - origin
    assert moved[:2] == pytest.approx([2.70600445976, 9.62691746426], abs=1e-6)


def georeferenced(tmp_path, *, scale, map_unit="METRE", schema="IFC4", project_unit="MILLI"):
    """A tiny model with an IfcMapConversion: project in millimetres, map in ``map_unit``."""
    f = ifcopenshell.file(schema=schema)
    unit = f.createIfcSIUnit(None, "LENGTHUNIT", project_unit, "METRE")
    origin = f.createIfcAxis2Placement3D(f.createIfcCartesianPoint((0.0, 0.0, 0.0)))
    context = f.createIfcGeometricRepresentationContext(None, "Model", 3, 1e-5, origin, None)
    f.createIfcProject(
        ifcopenshell.guid.new(),
        Name="P",
        UnitsInContext=f.createIfcUnitAssignment([unit]),
        RepresentationContexts=[context],
    )
    if schema != "IFC2X3":
        crs_unit = f.createIfcSIUnit(None, "LENGTHUNIT", None, map_unit) if map_unit else None
        crs = f.createIfcProjectedCRS("EPSG:25832", MapUnit=crs_unit)
        f.createIfcMapConversion(context, crs, 500000.0, 5000000.0, 100.0, 1.0, 0.0, scale)
    path = tmp_path / "geo.ifc"
    f.write(str(path))
    return open_model(path)


@pytest.mark.parametrize("scale", [None, 1.0])
def test_a_scale_that_ignores_millimetres_is_replaced_by_the_unit_ratio(tmp_path, scale):
    model = georeferenced(tmp_path, scale=scale)
    with pytest.warns(FvWarning, match="length units differ; using their ratio, 0.001"):
        conversion = map_conversion(model)
    assert conversion.to_map(np.array([1.0, 2.0, 3.0])).tolist() == pytest.approx(
        [500001.0, 5000002.0, 103.0]
    )


def test_a_grid_factor_in_the_scale_is_kept(tmp_path):
    model = georeferenced(tmp_path, scale=0.0009996)
    with warnings.catch_warnings():
        warnings.simplefilter("error", FvWarning)
        conversion = map_conversion(model)
    assert conversion.to_map(np.array([1000.0, 0.0, 0.0]))[0] == pytest.approx(500999.6)


def test_a_scale_that_fits_no_units_is_refused(tmp_path):
    model = georeferenced(tmp_path, scale=0.5)
    with pytest.raises(ModelError, match=r"Scale is 0.5; expected about 0.001 map units per"):
        map_conversion(model)


def test_a_model_without_a_map_conversion_is_refused(tmp_path):
    with pytest.raises(ModelError, match="IFC2X3, which has no IfcMapConversion"):
        map_conversion(georeferenced(tmp_path, scale=None, schema="IFC2X3"))
    with pytest.raises(ModelError, match="has no IfcMapConversion"):
        map_conversion(open_model(SAMPLE_MODELS / "square_extrusion.ifc"))


def test_a_map_conversion_turns_and_scales_as_ifc_says():
    conversion = MapConversion(
        origin=(10.0, 20.0, 5.0), angle=math.pi / 2, scale=2.0, project_unit=1.0, map_unit=1.0
    )
    # Project x points north on the map; each project metre is two map units.
    assert conversion.to_map(np.array([1.0, 0.0, 1.0])).tolist() == pytest.approx([10.0, 22.0, 7.0])


# ----------------------------------------------------------------------------- observations


def test_observations_are_pixels_or_camera_points(tmp_path):
    pixels = read_observations(write(tmp_path / "p.csv", "name,u,v\nS1,10.5,20\nS2,0,0\n"))
    assert pixels.kind == "pixel" and pixels.values["S1"].tolist() == [10.5, 20.0]
    points = read_observations(write(tmp_path / "c.csv", "name,x,y,z\nS1,0.1,-0.2,1.5\n"))
    assert points.kind == "camera"
    assert observe(points, None)["S1"].tolist() == [0.1, -0.2, 1.5]


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("name,u,v,x,y,z\nS1,1,2,3,4,5\n", "has both u,v and x,y,z"),
        ("name,a,b\nS1,1,2\n", "has neither u,v nor x,y,z"),
        ("id,u,v\nS1,1,2\n", "has no name"),
        ("name,x,y,z\nS1,0,0,1\nS2,0,0,-1\n", r"line 3: observation 'S2' has z = -1 m"),
        ("name,u,v\nS1,1,x\n", r"line 2: field v of observation 'S1' is 'x'"),
    ],
)
def test_a_bad_observations_file_is_refused_naming_the_line(tmp_path, text, expected):
    with pytest.raises(StakeError, match=expected):
        read_observations(write(tmp_path / "o.csv", text))


#: Pixels on the wall 2 m away (848 x 480), round the square frame 1.5 m away.
WALL = {
    "A": (100.3, 80.6),
    "B": (700.2, 400.1),
    "C": (150.0, 420.0),
    "D": (760.0, 60.0),
    "E": (424.0, 240.0),
}


@pytest.fixture(scope="module")
def wall_capture():
    scene = simulate_capture(
        paper_frame("square"),
        pose_facing(1.5),
        frames=10,
        intrinsics=d455_intrinsics(),
        wall_distance=2.0,
        seed=3,
    )
    assert all(scene.surface[round(v), round(u)] == 1 for u, v in WALL.values())
    return scene.capture


def truth(capture: Capture, u: float, v: float) -> np.ndarray:
    return capture.intrinsics.rays(np.array(u), np.array(v)) * 2.0


def test_wall_pixels_are_deprojected_within_a_few_millimetres(wall_capture):
    points = observe(Observations("pixel", WALL), wall_capture)
    for name, (u, v) in WALL.items():
        assert np.linalg.norm(points[name] - truth(wall_capture, u, v)) < 0.004, name


def test_a_hole_or_a_flying_pixel_at_the_stake_does_not_move_it(wall_capture):
    depth = wall_capture.depth.copy()
    depth[:, 81, 100] = 0  # A: no data at its pixel in every frame
    depth[:, 399:402, 699:702] = 0  # B: a hole round it ...
    depth[:, 400, 700] = 2300  # ... and a flying pixel 30 cm behind it
    depth[:, 420, 150] = 1700  # C: a flying pixel 30 cm in front
    damaged = Capture(
        depth, wall_capture.depth_scale, wall_capture.intrinsics, device=wall_capture.device
    )
    filtered = filter_capture(damaged)
    assert np.isnan(filtered[81, 100]) and filtered[400, 700] > 2.2 and filtered[420, 150] < 1.8
    points = observe(Observations("pixel", WALL), damaged)
    for name in "ABC":
        assert np.linalg.norm(points[name] - truth(wall_capture, *WALL[name])) < 0.004, name


def test_a_pixel_on_a_slanted_surface_takes_the_depth_of_the_plane(wall_capture):
    cam = d455_intrinsics(212, 120)
    v, u = np.mgrid[0:120, 0:212]
    plane_q = 1 / 1.5 + 0.002 * (u - 106) - 0.001 * (v - 60)  # 1/z linear: a plane
    depth = 1.0 / plane_q
    depth[40, 50] = np.nan
    points = observe(Observations("pixel", {"P": (50.0, 40.0)}), depth, cam)
    expected = 1.0 / (1 / 1.5 + 0.002 * (50 - 106) - 0.001 * (40 - 60))
    assert points["P"][2] == pytest.approx(expected, abs=1e-9)


def test_a_pixel_outside_the_image_or_on_no_data_is_refused(wall_capture):
    cam = d455_intrinsics(212, 120)
    depth = np.full((120, 212), 2.0)
    depth[:, :40] = np.nan
    with pytest.raises(StakeError, match=r"stake 'S1': pixel \(212\.5, 3\) is outside the 212x120"):
        observe(Observations("pixel", {"S1": (212.5, 3.0)}), depth, cam)
    with pytest.raises(
        StakeError, match=r"stake 'S2': pixel \(10, 60\) has depth at only 0 pixels"
    ):
        observe(Observations("pixel", {"S2": (10.0, 60.0)}), depth, cam)
    with pytest.raises(StakeError, match="needs its Intrinsics"):
        observe(Observations("pixel", {"S1": (1.0, 1.0)}), depth)


def test_observations_with_a_column_of_the_other_kind_are_refused(tmp_path):
    path = tmp_path / "obs.csv"
    path.write_text("name,u,v,z\nS1,100,120,1.5\n")
    with pytest.raises(StakeError, match="the column\\(s\\) z beside u,v"):
        read_observations(path)


def test_sightings_keep_the_pixel_the_depth_and_their_standard_deviations(wall_capture):
    observations = Observations("pixel", WALL)
    seen = sightings(observations, wall_capture, sigma_px={"E": 0.3})
    points = observe(observations, wall_capture)
    share = depth_noise_share(wall_capture.frames)
    for name, (u, v) in WALL.items():
        sighting = seen[name]
        assert isinstance(sighting, StakeSighting) and sighting.pixel.tolist() == [u, v]
        assert np.allclose(sighting.point, points[name], atol=1e-12)
        expected = share * D455.depth_rms(sighting.point[2], wall_capture.intrinsics.fx)
        assert sighting.sigma_depth == pytest.approx(expected, rel=1e-9)
        # A wall facing the camera: over a pixel its depth changes by far less than its noise.
        assert np.abs(sighting.depth_slope).max() < 0.2 * sighting.sigma_depth
        assert sighting.sigma_px == (0.3 if name == "E" else 1.0)


def test_a_sighting_on_a_slanted_surface_ties_its_depth_to_its_pixel():
    cam = d455_intrinsics(212, 120)
    v, u = np.mgrid[0:120, 0:212]
    depth = 1.0 / (1 / 1.5 + 0.002 * (u - 106) - 0.001 * (v - 60))
    seen = sightings(Observations("pixel", {"P": (50.0, 40.0)}), depth, cam)["P"]
    z = seen.point[2]
    # d(1/z) = 0.002 du - 0.001 dv, so dz/du = -0.002 z² and dz/dv = 0.001 z².
    assert seen.depth_slope == pytest.approx([-0.002 * z**2, 0.001 * z**2], rel=0.01)
    covariance = seen.covariance
    assert covariance[0, 2] == pytest.approx(seen.depth_slope[0]) and covariance[1, 1] == 1.0
    assert seen.sigma_depth == pytest.approx(float(D455.depth_rms(z, cam.fx)))  # one frame


def test_a_sighting_outside_the_image_names_the_file_the_stake_and_the_image_size(tmp_path):
    cam = d455_intrinsics(212, 120)
    path = write(tmp_path / "obs.csv", "name,u,v\nS1,10,10\nS7,212.5,3\n")
    with pytest.raises(StakeError) as caught:
        sightings(read_observations(path), np.full((120, 212), 2.0), cam)
    assert str(caught.value) == (
        f"{path}: stake 'S7': pixel (212.5, 3) is outside the 212x120 depth image."
    )


def test_sightings_refuse_camera_points_and_bad_standard_deviations(tmp_path):
    cam = d455_intrinsics(212, 120)
    depth = np.full((120, 212), 2.0)
    points = read_observations(write(tmp_path / "c.csv", "name,x,y,z\nS1,0.1,-0.2,1.5\n"))
    with pytest.raises(StakeError, match="camera-frame observations .* have no pixel"):
        sightings(points, depth, cam)
    pixels = Observations("pixel", {"S1": (100.0, 60.0)})
    with pytest.raises(StakeError, match="sigma_px of stake 'S1' is 0"):
        sightings(pixels, depth, cam, sigma_px=0)
    with pytest.raises(StakeError, match="sigma_px names S9, which is not observed"):
        sightings(pixels, depth, cam, sigma_px={"S9": 0.3})
    with pytest.raises(StakeError, match="frames is 0"):
        sightings(pixels, depth, cam, frames=0)
    with pytest.raises(StakeError, match="sigma_depth is 0"):
        StakeSighting(pixel=(1.0, 2.0), point=(0.0, 0.0, 1.0), sigma_px=1.0, sigma_depth=0)
