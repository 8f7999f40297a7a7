"""``fv export-cloud`` and :mod:`fv_vision.cloud`: the clouds read back with laspy and plyfile
hold the filtered depth deprojected into the project frame, with the capture's infrared and
colour, in the unit asked for, only the measured regions when asked, and bad input is one
sentence with exit status 2."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import laspy
import numpy as np
import plyfile
import pytest
from conftest import SAMPLE_MODELS
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from fv_bim import cli
from fv_vision import sim
from fv_vision.camera import Intrinsics
from fv_vision.capture import Capture, load_capture, save_capture
from fv_vision.cloud import capture_cloud, read_outline, region_mask
from fv_vision.cloud_write import write_cloud
from fv_vision.errors import OutputError
from fv_vision.filters import filter_capture

CAPTURES = SAMPLE_MODELS / "captures"
# A turn of 30° about z, the camera's y down onto project -z, and a site 500 km out: where
# float32 would keep decimetres.
_C, _S = math.cos(math.radians(30)), math.sin(math.radians(30))
SITE = np.array(
    [
        [_C, 0.0, -_S, 512345.678],
        [_S, 0.0, _C, 5400123.456],
        [0.0, -1.0, 0.0, 301.25],
        [0.0, 0.0, 0.0, 1.0],
    ]
)
LAS_HALF_STEP = 0.5e-4 + 1e-9  # 0.1 mm steps, metres


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """A simulated square frame 1.3 m in front of a D455 (424 x 240), with infrared and colour,
    saved as a capture, with the transform JSON fv register would write."""
    folder = tmp_path_factory.mktemp("cloud")
    shot = sim.simulate_capture(
        sim.paper_frame("square"),
        sim.pose_facing(1.3, yaw_deg=10),
        frames=6,
        intrinsics=sim.d455_intrinsics(424, 240),
        ir_frames=3,
        seed=3,
    )
    capture_path = save_capture(shot.capture, folder / "square.npz")
    transform = folder / "T.json"
    transform.write_text(
        json.dumps({"matrix": SITE.tolist(), "rms": 0.001, "residuals": {}, "rejected": []})
    )
    capture = load_capture(capture_path)
    return {
        "shot": shot,
        "capture_path": capture_path,
        "capture": capture,
        "depth": filter_capture(capture),
        "transform": transform,
        "folder": folder,
    }


def deprojected(depth: np.ndarray, cam: Intrinsics, matrix: np.ndarray):
    """Our own reading of DESIGN.md: every pixel with depth, row-major, to the project frame."""
    rows, cols = np.nonzero(np.isfinite(depth))
    z = depth[rows, cols]
    camera = np.stack([(cols - cam.ppx) / cam.fx * z, (rows - cam.ppy) / cam.fy * z, z], axis=1)
    return camera @ matrix[:3, :3].T + matrix[:3, 3], rows, cols


def export(*args) -> int:
    return cli.main(["export-cloud", *map(str, args)])


def assert_one_line_error(status: int, err: str, *needles: str) -> None:
    lines = err.strip().splitlines()
    assert status == 2 and len(lines) == 1 and "Traceback" not in err, err
    assert all(needle in lines[0] for needle in needles), lines[0]


# --- the points ---------------------------------------------------------------------------


def test_las_holds_the_filtered_depth_in_project_coordinates_to_a_tenth_of_a_mm(
    scene, tmp_path, capsys
):
    out = tmp_path / "cloud.las"
    assert export(scene["capture_path"], "--transform", scene["transform"], "-o", out) == 0
    printed = capsys.readouterr().out
    las = laspy.read(out)
    expected, rows, cols = deprojected(scene["depth"], scene["capture"].intrinsics, SITE)
    assert len(las.points) == len(expected) > 0.8 * scene["depth"].size
    assert np.abs(las.xyz - expected).max() <= LAS_HALF_STEP
    assert las.header.version == "1.4" and las.header.point_format.id == 7
    assert np.allclose(las.header.scales, 1e-4)
    assert (np.abs(las.header.offsets - expected.min(axis=0)) < 1.0).all()  # near the site
    wkt = las.header.vlrs.get("WktCoordinateSystemVlr")[0].string
    assert 'UNIT["metre",1.0]' in wkt and "project" in wkt
    assert f"{len(expected)} points, project frame, metres" in printed
    assert "intensity: left infrared, mean of 3 frames" in printed and "colour: RGB" in printed


def test_intensity_is_the_mean_infrared_and_colour_the_capture_s_at_each_point(scene, tmp_path):
    las_path, ply_path = tmp_path / "c.las", tmp_path / "c.ply"
    for out in (las_path, ply_path):
        assert export(scene["capture_path"], "--transform", scene["transform"], "-o", out) == 0
    capture = scene["capture"]
    _, rows, cols = deprojected(scene["depth"], capture.intrinsics, SITE)
    ir = capture.ir[:, rows, cols].astype(np.float64).mean(axis=0)
    rgb = capture.color[rows, cols]
    assert np.ptp(ir) > 20 and np.ptp(rgb) > 20  # the test sees different surfaces
    las = laspy.read(las_path)
    assert np.abs(las.intensity / 257.0 - ir).max() <= 0.5 / 257 + 1e-9
    assert np.array_equal(np.stack([las.red, las.green, las.blue], 1), rgb.astype(int) * 257)
    vertex = plyfile.PlyData.read(str(ply_path))["vertex"]
    assert np.array_equal(vertex["intensity"], las.intensity)
    assert np.array_equal(np.stack([vertex["red"], vertex["green"], vertex["blue"]], 1), rgb)


def test_ply_is_binary_float64_exactly_the_deprojected_points(scene, tmp_path):
    out = tmp_path / "cloud.ply"
    assert export(scene["capture_path"], "--transform", scene["transform"], "-o", out) == 0
    ply = plyfile.PlyData.read(str(out))
    assert not ply.text and ply.byte_order == "<" and "frame project" in ply.comments
    vertex = ply["vertex"]
    assert all(vertex[axis].dtype == np.float64 for axis in "xyz")
    xyz = np.stack([vertex["x"], vertex["y"], vertex["z"]], axis=1)
    expected, _, _ = deprojected(scene["depth"], scene["capture"].intrinsics, SITE)
    assert np.allclose(xyz, expected, rtol=0, atol=1e-9)


def test_laz_reads_back_as_the_same_points(scene, tmp_path):
    las_path, laz_path = tmp_path / "c.las", tmp_path / "c.laz"
    for out in (las_path, laz_path):
        assert export(scene["capture_path"], "--transform", scene["transform"], "-o", out) == 0
    las, laz = laspy.read(las_path), laspy.read(laz_path)
    assert laz.header.are_points_compressed and laz_path.stat().st_size < las_path.stat().st_size
    assert np.array_equal(laz.X, las.X) and np.array_equal(laz.intensity, las.intensity)


def test_a_plain_4x4_list_is_a_transform_too(scene, tmp_path):
    plain = tmp_path / "plain.json"
    plain.write_text(json.dumps(SITE.tolist()))
    out = tmp_path / "c.ply"
    assert export(scene["capture_path"], "--transform", plain, "-o", out) == 0
    vertex = plyfile.PlyData.read(str(out))["vertex"]
    expected, _, _ = deprojected(scene["depth"], scene["capture"].intrinsics, SITE)
    assert np.allclose(vertex["z"], expected[:, 2], atol=1e-9)


def test_distorted_intrinsics_are_undone_points_project_back_onto_their_pixels():
    cam = Intrinsics(
        width=64,
        height=48,
        fx=60.0,
        fy=61.0,
        ppx=31.0,
        ppy=24.5,
        model="inverse_brown_conrady",
        coeffs=(0.12, -0.05, 0.001, -0.002, 0.01),
    )
    rng = np.random.default_rng(1)
    depth = rng.uniform(0.8, 2.0, (48, 64))
    depth[5:9, 10:30] = np.nan
    capture = Capture(np.full((1, 48, 64), 1000, np.uint16), 0.001, cam)
    cloud = capture_cloud(capture, depth=depth)
    pixels = cam.project(cloud.points)
    assert np.allclose(pixels, cloud.pixels, atol=1e-6)
    assert np.allclose(cloud.points[:, 2], depth[cloud.pixels[:, 1], cloud.pixels[:, 0]])
    naive = (cloud.pixels[:, 0] - cam.ppx) / cam.fx * cloud.points[:, 2]
    assert np.abs(cloud.points[:, 0] - naive).max() > 0.01  # the distortion did matter


@settings(max_examples=40, deadline=None)
@given(
    angles=st.tuples(*[st.floats(-math.pi, math.pi)] * 3),
    shift=st.tuples(*[st.floats(-1e6, 1e6)] * 3),
)
def test_a_random_rigid_transform_carries_the_camera_cloud_exactly(angles, shift):
    matrix = np.eye(4)
    matrix[:3, :3] = Rotation.from_euler("xyz", angles).as_matrix()
    matrix[:3, 3] = shift
    cam = Intrinsics(width=8, height=6, fx=8.0, fy=8.0, ppx=4.0, ppy=3.0)
    depth = np.linspace(0.5, 3.0, 48).reshape(6, 8)
    capture = Capture(np.ones((1, 6, 8), np.uint16), 0.001, cam)
    camera = capture_cloud(capture, depth=depth).points
    project = capture_cloud(capture, depth=depth, transform=matrix).points
    back = (project - matrix[:3, 3]) @ matrix[:3, :3]
    assert np.allclose(back, camera, atol=1e-9)


# --- units ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("option", "per_metre", "scale", "wkt_unit"),
    [
        (["--units", "mm"], 1000.0, 0.1, 'UNIT["millimetre",0.001]'),
        (["--units", "ft"], 1 / 0.3048, 1e-4, 'UNIT["foot",0.3048]'),
        (
            ["--units", "project", "--model", SAMPLE_MODELS / "stud_wall_mm.ifc"],
            1000.0,
            0.1,
            "millimetre",
        ),
        (
            ["--units", "project", "--model", SAMPLE_MODELS / "square_extrusion.ifc"],
            1.0,
            1e-4,
            "metre",
        ),
    ],
)
def test_units_scale_the_coordinates_and_are_named_in_the_file(
    scene, tmp_path, option, per_metre, scale, wkt_unit
):
    out = tmp_path / "c.las"
    assert export(scene["capture_path"], "--transform", scene["transform"], "-o", out, *option) == 0
    las = laspy.read(out)
    expected, _, _ = deprojected(scene["depth"], scene["capture"].intrinsics, SITE)
    assert np.allclose(las.header.scales, scale)
    # Still a tenth of a millimetre or better, now counted in the unit.
    assert np.abs(las.xyz / per_metre - expected).max() <= LAS_HALF_STEP
    assert wkt_unit in las.header.vlrs.get("WktCoordinateSystemVlr")[0].string


def test_ply_in_millimetres_says_so(scene, tmp_path):
    out = tmp_path / "c.ply"
    status = export(
        scene["capture_path"], "--transform", scene["transform"], "-o", out, "--units", "mm"
    )
    assert status == 0
    ply = plyfile.PlyData.read(str(out))
    expected, _, _ = deprojected(scene["depth"], scene["capture"].intrinsics, SITE)
    assert np.allclose(ply["vertex"]["x"], 1000 * expected[:, 0], rtol=0, atol=1e-6)
    assert "units millimetre (0.001 m)" in ply.comments


# --- regions -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def outline_json(scene):
    path = scene["folder"] / "outline.json"
    seed = sim.board_seed(scene["shot"])
    status = cli.main(
        [
            "extract",
            str(scene["capture_path"]),
            "--seed",
            f"{seed[0]},{seed[1]}",
            "--json",
            str(path),
        ]
    )
    assert status == 0
    return path


def test_regions_keep_the_frame_face_and_nothing_else(scene, outline_json, tmp_path, capsys):
    capture, depth = scene["capture"], scene["depth"]
    outline = read_outline(outline_json, capture.intrinsics)
    mask = region_mask(depth, capture.intrinsics, [outline])
    front = scene["shot"].front_mask & np.isfinite(depth)
    assert (mask & front).sum() >= 0.97 * mask.sum()  # what it keeps is the face
    assert (mask & front).sum() >= 0.90 * front.sum()  # and it keeps most of the face
    out = tmp_path / "face.ply"
    status = export(
        scene["capture_path"],
        "--transform",
        scene["transform"],
        "-o",
        out,
        "--regions",
        outline_json,
    )
    assert status == 0 and "in 1 region," in capsys.readouterr().out
    vertex = plyfile.PlyData.read(str(out))["vertex"]
    xyz = np.stack([vertex["x"], vertex["y"], vertex["z"]], axis=1)
    assert len(xyz) == mask.sum()
    # Back in the camera frame every point lies within the default band of the face's plane.
    camera = (xyz - SITE[:3, 3]) @ SITE[:3, :3]
    assert np.abs(camera @ outline.normal + outline.d).max() <= max(0.01, 4 * outline.rms)


def test_a_narrower_band_keeps_fewer_points(scene, outline_json, tmp_path):
    counts = []
    for band in ("0.02", "0.001"):
        out = tmp_path / f"b{band}.las"
        argv = [scene["capture_path"], "--transform", scene["transform"], "-o", out]
        assert export(*argv, "--regions", outline_json, "--band", band) == 0
        counts.append(len(laspy.read(out).points))
    assert counts[0] > counts[1] > 0


def test_an_outline_of_another_view_is_refused(scene, tmp_path, capsys):
    far = json.loads((scene["folder"] / "outline.json").read_text())
    far["plane"]["d"] = -5.0  # a plane 5 m away, where this capture sees nothing
    path = tmp_path / "other.json"
    path.write_text(json.dumps(far))
    out = tmp_path / "c.las"
    status = export(
        scene["capture_path"], "--transform", scene["transform"], "-o", out, "--regions", path
    )
    assert_one_line_error(status, capsys.readouterr().err, "other.json", "no pixel")
    assert not out.exists()


@pytest.mark.parametrize(
    ("payload", "needle"),
    [
        ({"frame": "camera"}, 'has no "outer"'),
        ({"outer": [[0, 0, 1], [1, 0, 1]], "plane": {"normal": [0, 0, -1], "d": 1}}, '"outer"'),
        ({"outer": [[0, 0, 1], [1, 0, 1], [1, 1, 1]], "plane": {"d": 1}}, '"plane"'),
        ({"frame": "project", "outer": []}, 'expected "camera"'),
    ],
)
def test_a_malformed_outline_json_is_named_with_its_field(scene, tmp_path, capsys, payload, needle):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(payload))
    out = tmp_path / "c.las"
    status = export(
        scene["capture_path"], "--transform", scene["transform"], "-o", out, "--regions", path
    )
    assert_one_line_error(status, capsys.readouterr().err, "bad.json", needle)
    assert not out.exists()


# --- real captures ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["square_ok", "pentagon_shift_10mm"])
def test_sample_capture_regions_lie_on_the_planned_face(name, tmp_path):
    """With the camera pose the capture was made from, the face's points land on the planned
    face's plane in project coordinates, off it by what the injected shift moved it along the
    face's normal (the pentagon's 10 mm along x is 5 mm across its face, turned 30° from x)."""
    truth = json.loads((CAPTURES / f"{name}.truth.json").read_text())
    entry = next(
        c
        for c in json.loads((CAPTURES / "manifest.json").read_text())["captures"]
        if c["name"] == name
    )
    transform = tmp_path / "T.json"
    transform.write_text(json.dumps(truth["camera"]["matrix"]))
    outline = tmp_path / "o.json"
    seed = ",".join(map(str, entry["seed"]))
    assert (
        cli.main(["extract", str(CAPTURES / f"{name}.npz"), "--seed", seed, "--json", str(outline)])
        == 0
    )
    out = tmp_path / "face.laz"
    argv = [CAPTURES / f"{name}.npz", "--transform", transform, "-o", out, "--regions", outline]
    assert export(*argv) == 0
    xyz = laspy.read(out).xyz
    planned = np.array(truth["elements"][0]["planned"]["project"]["outer"])
    normal = np.cross(planned[1] - planned[0], planned[2] - planned[0])
    normal /= np.linalg.norm(normal)
    moved = sum(np.array(m["shift"]) for m in truth["moves"]) @ normal if truth["moves"] else 0.0
    distance = (xyz - planned[0]) @ normal - moved
    assert len(xyz) > 5000
    assert abs(np.median(distance)) < 0.002 and np.percentile(np.abs(distance), 95) < 0.006


def test_the_real_d435_recording_exports_with_its_colour(d435_bag, tmp_path, capsys):
    transform = tmp_path / "T.json"
    transform.write_text(json.dumps(SITE.tolist()))
    out = tmp_path / "corner.ply"
    assert export(d435_bag, "--transform", transform, "-o", out) == 0
    printed = capsys.readouterr().out
    assert "intensity: none (the capture has no infrared)" in printed and "colour: RGB" in printed
    capture = load_capture(d435_bag)
    expected, rows, cols = deprojected(filter_capture(capture), capture.intrinsics, SITE)
    vertex = plyfile.PlyData.read(str(out))["vertex"]
    assert "intensity" not in vertex.data.dtype.names and len(vertex) == len(expected) > 1e5
    assert np.allclose(vertex["y"], expected[:, 1], atol=1e-9)
    assert np.array_equal(vertex["green"], capture.color[rows, cols, 1])


# --- bad input: one sentence, exit 2, nothing written -------------------------------------------


def test_bad_transforms_are_one_sentence_through_the_real_entry_point(scene, tmp_path):
    sheared, scaled = SITE.copy(), SITE.copy()
    sheared[0, 1] += 0.05
    scaled[:3, :3] *= 1.01
    cases = {
        "missing.json": (None, "no such file"),
        "sheared.json": (sheared.tolist(), "not a rotation"),
        "scaled.json": ({"matrix": scaled.tolist()}, "register without --similarity"),
        "three.json": ({"matrix": np.eye(3).tolist()}, "4x4"),
        "nojson.json": ("{not json", "is not JSON"),
    }
    out = tmp_path / "c.las"
    for name, (payload, needle) in cases.items():
        path = tmp_path / name
        if isinstance(payload, str):
            path.write_text(payload)
        elif payload is not None:
            path.write_text(json.dumps(payload))
        done = subprocess.run(
            [
                sys.executable,
                "-m",
                "fv_bim.cli",
                "export-cloud",
                str(scene["capture_path"]),
                "--transform",
                str(path),
                "-o",
                str(out),
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert_one_line_error(done.returncode, done.stderr, name, needle)
    assert not out.exists()


def test_an_unknown_suffix_is_refused_before_any_work(scene, tmp_path, capsys):
    out = tmp_path / "cloud.xyz"
    status = export(scene["capture_path"], "--transform", scene["transform"], "-o", out)
    assert_one_line_error(status, capsys.readouterr().err, "cloud.xyz", ".las, .laz or .ply")
    assert list(tmp_path.iterdir()) == []


def test_an_output_over_an_input_is_refused_and_the_input_kept(scene, tmp_path, capsys):
    transform = tmp_path / "T.ply"  # an odd name, but a user's: the output must not replace it
    transform.write_text(json.dumps(SITE.tolist()))
    before = transform.read_bytes()
    status = export(scene["capture_path"], "--transform", transform, "-o", transform)
    assert_one_line_error(status, capsys.readouterr().err, "overwrite an input")
    assert transform.read_bytes() == before
    capture_bytes = scene["capture_path"].read_bytes()
    status = export(scene["capture_path"], "--transform", transform, "-o", scene["capture_path"])
    assert status == 2 and scene["capture_path"].read_bytes() == capture_bytes


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--units", "project"], "needs --model"),
        (["--model", str(SAMPLE_MODELS / "stud_wall_mm.ifc")], "only used with --units project"),
        (["--band", "0.01"], "--band applies to --regions"),
        (["--units", "project", "--model", "nothere.ifc"], "nothere.ifc"),
    ],
)
def test_option_mistakes_are_one_sentence(scene, tmp_path, capsys, extra, needle):
    out = tmp_path / "c.las"
    status = export(scene["capture_path"], "--transform", scene["transform"], "-o", out, *extra)
    assert_one_line_error(status, capsys.readouterr().err, needle)
    assert not out.exists()


def test_a_missing_transform_option_is_a_usage_error(scene, capsys):
    with pytest.raises(SystemExit) as done:
        export(scene["capture_path"], "-o", "c.las")
    assert done.value.code == 2 and "--transform" in capsys.readouterr().err


def test_several_regions_are_their_union_and_a_stray_one_is_warned_of(
    scene, outline_json, tmp_path, capsys
):
    stray = json.loads(outline_json.read_text())
    stray["plane"]["d"] += 0.3  # its plane 30 cm off the face: it keeps (almost) nothing
    stray_path = tmp_path / "stray.json"
    stray_path.write_text(json.dumps(stray))
    counts = []
    for regions in ([outline_json], [outline_json, stray_path]):
        out = tmp_path / f"r{len(regions)}.las"
        argv = [scene["capture_path"], "--transform", scene["transform"], "-o", out]
        assert export(*argv, "--regions", *regions) == 0
        counts.append(len(laspy.read(out).points))
    assert counts[0] == counts[1] > 0
    err = capsys.readouterr().err
    assert "warning: " in err and "stray.json: keeps" in err and "outline.json" not in err


def test_a_capture_without_infrared_or_colour_writes_points_alone(tmp_path):
    cam = Intrinsics(width=16, height=12, fx=16.0, fy=16.0, ppx=8.0, ppy=6.0)
    capture = Capture(np.full((1, 12, 16), 1200, np.uint16), 0.001, cam)
    cloud = capture_cloud(capture, depth=np.full((12, 16), 1.2), transform=SITE)
    assert cloud.intensity is None and cloud.color is None
    las = laspy.read(write_cloud(cloud, tmp_path / "bare.las"))
    assert las.header.point_format.id == 6 and not las.intensity.any() and len(las.points) == 192
    ply = plyfile.PlyData.read(str(write_cloud(cloud, tmp_path / "bare.ply")))
    assert ply["vertex"].data.dtype.names == ("x", "y", "z")


def test_a_cloud_too_wide_for_las_integers_is_refused_and_nothing_is_left(tmp_path):
    cam = Intrinsics(width=2, height=1, fx=1.0, fy=1.0, ppx=0.5, ppy=0.5)
    capture = Capture(np.ones((1, 1, 2), np.uint16), 0.001, cam)
    cloud = capture_cloud(capture, depth=np.array([[1.0, 400000.0]]))  # 400 km apart
    with pytest.raises(OutputError, match="more than LAS holds"):
        write_cloud(cloud, tmp_path / "wide.las")
    assert list(tmp_path.iterdir()) == []
    assert len(plyfile.PlyData.read(str(write_cloud(cloud, tmp_path / "wide.ply")))["vertex"]) == 2
