"""``fv simulate``: captures of the sample plans, with a known as-built truth.

The truth is checked against what was asked for (a 10 mm shift moves the planned face by
10 mm, in a metre and a millimetre model), and the render against the truth (the stakes'
pixels deproject onto the surveyed stakes, the rendered face covers the projected as-built
face), so a wrong pose, unit or frame convention fails.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil

import numpy as np
import pytest
import shapely
from conftest import SAMPLE_MODELS

import fv_bim.cli as cli
from fv_bim import simulate as fs
from fv_bim.model import open_model
from fv_bim.register import register
from fv_bim.simulate import result as simulate_result
from fv_bim.simulate.pose import rotation
from fv_bim.stakes import Observations, observe
from fv_vision.capture import load_capture
from fv_vision.errors import ElementError, FvError, FvWarning
from fv_vision.sim import SURFACES

SQUARE = "2wm$rOUkDVYxf97ugwTJKF"
WALL = "3zMXg0jFrK8ARQvKAY0Kx4"
FRONT = SURFACES.index("front")


@pytest.fixture(scope="module")
def square():
    return open_model(SAMPLE_MODELS / "square_extrusion.ifc")


@pytest.fixture(scope="module")
def wall():
    return open_model(SAMPLE_MODELS / "stud_wall_mm.ifc")


def small_camera(model, element, distance, **options) -> fs.CameraPose:
    matrix = fs.camera_facing(model, element, distance=distance, yaw_deg=options.pop("yaw", 0.0))
    settings = {"width": 212, "height": 120, "frames": 1, "noise": False} | options
    return fs.CameraPose(matrix, **settings)


def rings(loops: dict) -> list[np.ndarray]:
    return [np.array(loops["outer"]), *(np.array(hole) for hole in loops["holes"])]


# --- the truth ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "name, element, distance",
    [("square_extrusion.ifc", SQUARE, 1.5), ("stud_wall_mm.ifc", WALL, 3.0)],
)
def test_a_10mm_shift_moves_the_true_face_by_10mm(name, element, distance):
    model = open_model(SAMPLE_MODELS / name)
    shift = np.array([0.006, -0.008, 0.0])  # 10 mm, in the project frame
    camera = small_camera(model, element, distance)
    run = fs.simulate(model, [element], camera, moves=[fs.Move(element, shift=shift)])
    truth = run.truth_json()
    (entry,) = truth["elements"]
    planned, built = rings(entry["planned"]["project"]), rings(entry["as_built"]["project"])
    assert len(planned) == len(built) > 1  # the frame's face with its openings
    for a, b in zip(planned, built, strict=True):
        np.testing.assert_allclose(b - a, np.broadcast_to(shift, a.shape), atol=1e-9)
    for member in entry["members"]:
        for a, b in zip(
            rings(member["planned"]["project"]), rings(member["as_built"]["project"]), strict=True
        ):
            np.testing.assert_allclose(b - a, np.broadcast_to(shift, a.shape), atol=1e-9)
    # The camera-frame loops are the project-frame loops seen from the camera.
    to_camera = np.linalg.inv(np.array(truth["camera"]["matrix"]))
    for p, c in zip(built, rings(entry["as_built"]["camera"]), strict=True):
        np.testing.assert_allclose(c, p @ to_camera[:3, :3].T + to_camera[:3, 3], atol=1e-12)


def test_the_millimetre_wall_is_simulated_in_metres(wall):
    run = fs.simulate(wall, [WALL], small_camera(wall, WALL, 3.0))
    (element,) = run.elements
    outer = element.planned_loops[0]
    width = np.ptp(
        outer[:, :2] @ np.array([math.cos(math.radians(30)), math.sin(math.radians(30))])
    )
    assert math.isclose(width, 1.2, abs_tol=1e-9) and math.isclose(np.ptp(outer[:, 2]), 2.4)
    assert len(element.planned_loops) == 4  # three openings between four studs
    depths = {round(member.shape.board_depth, 9) for member in element.members}
    assert depths == {0.089}


def members_named(model) -> dict[str, str]:
    return {member.Name: member.GlobalId for member in model.file.by_type("IfcMember")}


def test_moving_one_member_turns_only_that_member_about_its_centroid(square):
    moved = members_named(square)["stud 2"]
    run = fs.simulate(
        square,
        [SQUARE],
        small_camera(square, SQUARE, 1.5),
        moves=[fs.Move(moved, rotate_deg=2.0)],
    )
    for member in run.elements[0].members:
        planned, built = member.loops(member.planned)[0], member.loops(member.as_built)[0]
        if member.global_id != moved:
            np.testing.assert_allclose(built, planned, atol=1e-12)
            continue
        np.testing.assert_allclose(built.mean(axis=0), planned.mean(axis=0), atol=1e-12)
        a, b = planned[1] - planned[0], built[1] - built[0]
        angle = math.degrees(math.atan2(np.linalg.norm(np.cross(a, b)), a @ b))
        assert math.isclose(angle, 2.0, rel_tol=1e-9)
        # The turn is in the face's plane: the face's normal did not move.
        np.testing.assert_allclose(member.as_built[:3, 2], member.planned[:3, 2], atol=1e-12)
    # The frame's face is the union of the members' faces, one stud turned: still one opening.
    element = run.elements[0]
    assert len(element.as_built_loops) == len(element.planned_loops) == 2
    in_plane = np.array([[math.sqrt(3) / 2, 0.5, 0.0], [0.0, 0.0, 1.0]]).T  # the face's axes
    planned = shapely.LinearRing(element.planned_loops[0] @ in_plane)
    moved = [planned.distance(shapely.Point(p)) for p in element.as_built_loops[0] @ in_plane]
    # The stud's ends swing 11 mm; the wedges it leaves beside the rails reach 44 mm in.
    assert 0.005 < max(moved) < 0.045


def test_a_turned_rail_opens_the_opening_to_the_outside(square):
    # Turned about its middle, the rail's end drops below the stud's foot: a wedge-shaped gap
    # joins the opening to the outside, and the face has no hole any more.
    rail = members_named(square)["top rail"]
    run = fs.simulate(
        square, [SQUARE], small_camera(square, SQUARE, 1.5), moves=[fs.Move(rail, rotate_deg=2.0)]
    )
    assert len(run.elements[0].as_built_loops) == 1


def test_the_rendered_face_covers_the_projected_as_built_face(square):
    camera = small_camera(square, SQUARE, 1.5, width=424, height=240, yaw=15.0)
    run = fs.simulate(square, [SQUARE], camera, moves=[fs.Move(SQUARE, shift=(0.02, 0, 0.01))])
    (element,) = run.elements
    cam = camera.intrinsics
    to_camera = camera.to_camera
    pixels = [
        cam.project(loop @ to_camera[:3, :3].T + to_camera[:3, 3])
        for loop in element.as_built_loops
    ]
    face = shapely.Polygon(pixels[0], pixels[1:])
    rendered = run.scene.surface == FRONT
    assert abs(rendered.sum() - face.area) < 0.05 * face.area
    v, u = np.nonzero(rendered)
    inside = shapely.contains_xy(face.buffer(1.0), u, v)
    assert inside.mean() > 0.999
    assert element.pixels == rendered.sum()


def test_observed_stakes_deproject_onto_the_surveyed_stakes(wall):
    camera = small_camera(wall, WALL, 3.0, width=424, height=240)
    run = fs.simulate(wall, [WALL], camera)
    assert sorted(run.observations) == ["S1", "S2", "S3", "S4", "S5"]
    cam = camera.intrinsics
    for name, (u, v) in run.observations.items():
        z = run.scene.true_depth[int(round(v)), int(round(u))]
        assert SURFACES[run.scene.surface[int(round(v)), int(round(u))]] == "stake"
        point = cam.deproject(np.array(u), np.array(v), np.array(z))
        project = camera.matrix[:3, :3] @ point + camera.matrix[:3, 3]
        np.testing.assert_allclose(project, run.stakes[name], atol=1e-3)
    assert run.observations_csv().splitlines()[0] == "name,u,v"


def test_the_observations_register_the_camera_where_it_stood(square):
    # The consumer's route: the robust pixel observation of fv_bim.stakes on the noisy capture,
    # then the least-squares registration, gives back the simulated camera pose.
    camera = fs.CameraPose(
        fs.camera_facing(square, SQUARE, distance=1.5, yaw_deg=10),
        width=424,
        height=240,
        frames=5,
        seed=2,
    )
    run = fs.simulate(square, [SQUARE], camera)
    seen = observe(Observations("pixel", dict(run.observations)), run.scene.capture)
    fit = register(seen, run.stakes)
    assert fit.rejected == () and fit.rms < 0.004
    np.testing.assert_allclose(fit.matrix[:3, 3], camera.matrix[:3, 3], atol=0.004)
    turn = (np.trace(fit.matrix[:3, :3].T @ camera.matrix[:3, :3]) - 1) / 2
    assert math.degrees(math.acos(min(turn, 1.0))) < 0.1


def test_stakes_out_of_view_are_left_out_with_a_warning_naming_them(square):
    camera = small_camera(square, SQUARE, 1.0)
    with pytest.warns(FvWarning, match=r"stakes not observed: .*S5 outside the image"):
        run = fs.simulate(square, [SQUARE], camera)
    assert "S5" in run.hidden and "S5" not in run.observations
    assert "S5" not in run.observations_csv()


def test_camera_facing_looks_at_the_face_centroid_from_the_distance(square):
    face_normal = np.array([0.5, -math.sqrt(3) / 2, 0.0])
    matrix = fs.camera_facing(square, SQUARE, distance=2.0)
    eye, forward = matrix[:3, 3], matrix[:3, 2]
    np.testing.assert_allclose(forward, -face_normal, atol=1e-12)
    np.testing.assert_allclose(matrix[:3, 1] @ [0, 0, 1], -1.0)  # camera y is down
    run = fs.simulate(
        square, [SQUARE], fs.CameraPose(matrix, width=212, height=120, frames=1, noise=False)
    )
    centre = shapely.Polygon(run.elements[0].planned_loops[0][:, [0, 2]]).centroid
    along = (np.array(run.elements[0].planned_loops[0]).mean(axis=0) - eye) @ forward
    assert math.isclose(along, 2.0, abs_tol=1e-9)
    assert math.isclose(eye[2], centre.y, abs_tol=1e-9)
    turned = fs.camera_facing(square, SQUARE, distance=2.0, yaw_deg=30, height_offset=0.5)
    assert math.isclose(turned[2, 3] - eye[2], 0.5, abs_tol=1e-9)
    assert math.isclose(math.degrees(math.acos(-turned[:3, 2] @ face_normal)), 30, abs_tol=15)
    portrait = fs.camera_facing(square, SQUARE, distance=2.0, roll_deg=90)
    np.testing.assert_allclose(portrait[:3, 2], forward, atol=1e-12)
    np.testing.assert_allclose(portrait[:3, 0], [0, 0, -1], atol=1e-12)  # image rows go up


def test_an_element_out_of_view_says_where_it_projects(square):
    matrix = fs.camera_facing(square, SQUARE, distance=1.5)
    turned = matrix.copy()
    turned[:3, :3] = matrix[:3, :3] @ rotation(np.array([0.0, 1.0, 0.0]), math.radians(80))
    camera = fs.CameraPose(turned, width=212, height=120, frames=1, noise=False)
    with pytest.raises(
        ElementError, match=r"is not in view of the camera: its face projects to u "
    ):
        fs.simulate(square, [SQUARE], camera)
    behind = matrix.copy()
    behind[:3, :3] = matrix[:3, :3] @ np.diag([-1.0, 1.0, -1.0])  # turned half round
    with pytest.raises(ElementError, match="lies behind it"):
        fs.simulate(square, [SQUARE], fs.CameraPose(behind, width=212, height=120, frames=1))


def test_a_move_of_an_element_not_simulated_is_refused(square):
    with pytest.raises(FvError, match=r"moves 'nope', which is not one of the simulated"):
        fs.simulate(square, [SQUARE], small_camera(square, SQUARE, 1.5), moves=[fs.Move("nope")])


# --- reading pose and deviation files --------------------------------------------------------


@pytest.mark.parametrize(
    "text, message",
    [
        ("{", "not valid JSON"),
        ("[1, 2]", "holds a list; expected a camera pose object"),
        ('{"eye": [0, 0, 0]}', "expected a field 'matrix'"),
        ('{"matrix": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}', "field 'matrix' is"),
        (
            '{"matrix": [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}',
            "matrix is not rigid",
        ),
        ('{"eye": [0, 0, 0], "target": [0, 0, 0]}', "eye and target are the same point"),
        ('{"eye": [0, 0, 0], "target": [1, "a", 0]}', "field 'target' is"),
        ('{"eye": [0, 0, 0], "target": [0, 0, 1]}', "parallel to up"),
        ('{"eye": [0, 0, 0], "target": [0, 1, 0], "width": true}', "field 'width' is True"),
        ('{"eye": [0, 0, 0], "target": [0, 1, 0], "frame": 3}', "field 'frame' is unknown"),
        ('{"eye": [0, 0, 0], "target": [0, 1, 0], "background": -1}', "field 'background' is -1"),
        ('{"eye": [0, 0, 0], "target": [0, 1, 0], "stake_radius": 0}', "field 'stake_radius' is 0"),
    ],
)
def test_a_malformed_camera_pose_names_the_field(tmp_path, text, message):
    path = tmp_path / "pose.json"
    path.write_text(text)
    with pytest.raises(FvError, match=message):
        fs.read_camera(path)


@pytest.mark.parametrize(
    "field, value, limit",
    [
        ("frames", 1_000_000_000, "300 frames"),
        ("width", 100_000, "1280"),
        ("height", 100_000, "800"),
    ],
)
def test_a_camera_pose_asking_for_more_than_a_capture_holds_is_refused(
    tmp_path, field, value, limit
):
    # A billion frames or 100000 x 100000 pixels once ended in a MemoryError.
    path = tmp_path / "pose.json"
    path.write_text(json.dumps({"eye": [0, 0, 0], "target": [0, 1, 0], field: value}))
    with pytest.raises(FvError) as caught:
        fs.read_camera(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: field {field!r} is {value}; expected at most {limit}")
    assert "\n" not in message


def test_a_camera_pose_at_the_size_limits_is_read(tmp_path):
    path = tmp_path / "pose.json"
    limits = {"width": 1280, "height": 800, "frames": 300}
    path.write_text(json.dumps({"eye": [0, 0, 0], "target": [0, 1, 0]} | limits))
    pose = fs.read_camera(path)
    assert (pose.width, pose.height, pose.frames) == (1280, 800, 300)


@pytest.mark.parametrize(
    "text, message",
    [
        ('{"move": []}', "field 'move' is unknown"),
        ('{"moves": {}}', "field 'moves' is missing or not a list"),
        ('{"moves": [{"shift": [0, 0, 0]}]}', r"moves\[0\] field 'element' is missing"),
        ('{"moves": [{"element": "a", "shift": [0, 0]}]}', r"moves\[0\] field 'shift' is \[0, 0\]"),
        ('{"moves": [{"element": "a", "rotate_deg": "2"}]}', r"moves\[0\] field 'rotate_deg'"),
        ('{"moves": [{"element": "a", "axis": [0, 0, 0]}]}', r"moves\[0\] field 'axis' is zero"),
        ('{"moves": [{"element": "a", "turn": 2}]}', r"moves\[0\] field 'turn' is unknown"),
    ],
)
def test_a_malformed_deviation_names_the_field(tmp_path, text, message):
    path = tmp_path / "dev.json"
    path.write_text(text)
    with pytest.raises(FvError, match=message):
        fs.read_moves(path)


# --- the command line ------------------------------------------------------------------------


def fv(*argv: str) -> int:
    return cli.main(list(argv))


@pytest.fixture
def pose(tmp_path):
    path = tmp_path / "pose.json"
    path.write_text(
        json.dumps(
            {
                "eye": [11.7, 2.9, 3.4],
                "target": [12.2, 5.2, 3.4],
                "width": 212,
                "height": 120,
                "frames": 2,
            }
        )
    )
    return path


def test_cli_writes_the_capture_observations_and_truth(tmp_path, pose, capsys):
    deviation = tmp_path / "dev.json"
    deviation.write_text(json.dumps({"moves": [{"element": SQUARE, "shift": [0.01, 0, 0]}]}))
    out = tmp_path / "cap.npz"
    status = fv(
        "simulate",
        str(SAMPLE_MODELS / "square_extrusion.ifc"),
        "--element",
        SQUARE,
        "--camera",
        str(pose),
        "--deviation",
        str(deviation),
        "-o",
        str(out),
    )
    assert status == 0
    capture = load_capture(out)
    assert capture.depth.shape == (2, 120, 212) and capture.intrinsics.width == 212
    lines = (tmp_path / "cap.obs.csv").read_text().splitlines()
    assert lines[0] == "name,u,v" and len(lines) == 6
    name, u, v = lines[1].split(",")
    assert name == "S1" and len(u.split(".")[1]) == 4
    truth = json.loads((tmp_path / "cap.truth.json").read_text())
    assert truth["moves"][0]["shift"] == [0.01, 0.0, 0.0]
    assert truth["elements"][0]["global_id"] == SQUARE
    assert SQUARE in capsys.readouterr().out


def test_cli_takes_a_stakes_csv_and_an_obs_path(tmp_path, pose):
    stakes = tmp_path / "stakes.csv"
    stakes.write_text("name,x,y,z\nA,11.74,4.85,3.0\n")
    obs = tmp_path / "seen.csv"
    status = fv(
        "simulate",
        str(SAMPLE_MODELS / "square_extrusion.ifc"),
        "--element",
        SQUARE,
        "--camera",
        str(pose),
        "--stakes",
        str(stakes),
        "-o",
        str(tmp_path / "c.npz"),
        "--obs",
        str(obs),
    )
    assert status == 0
    assert obs.read_text().splitlines()[1].startswith("A,")


@pytest.mark.parametrize(
    "change, message",
    [
        ({"element": "0000000000000000000000"}, "no element has GlobalId"),
        ({"out": "missing/cap.npz"}, "the output folder"),
        ({"out": "cap.png"}, "expected a capture path ending in .npz"),
        (
            {"pose": '{"eye": [11.7, 2.9, 3.4], "target": [12.2, 5.2], "width": 212}'},
            "field 'target' is",
        ),
        (
            {
                "pose": '{"eye": [12.2, 8.0, 3.4], "target": [12.2, 12.0, 3.4], "width": 212, '
                '"height": 120}'
            },
            "shows no face to the camera|is not in view",
        ),
        (
            {"deviation": '{"moves": [{"element": "x", "shift": [0, 0, 0]}]}'},
            "not one of the simulated elements",
        ),
    ],
)
def test_cli_bad_input_is_one_sentence_exit_2_and_writes_nothing(
    tmp_path, pose, capsys, change, message
):
    if "pose" in change:
        pose.write_text(change["pose"])
    argv = [
        "simulate",
        str(SAMPLE_MODELS / "square_extrusion.ifc"),
        "--element",
        change.get("element", SQUARE),
        "--camera",
        str(pose),
        "-o",
        str(tmp_path / change.get("out", "cap.npz")),
    ]
    if "deviation" in change:
        (tmp_path / "dev.json").write_text(change["deviation"])
        argv += ["--deviation", str(tmp_path / "dev.json")]
    before = sorted(p.name for p in tmp_path.iterdir())
    assert fv(*argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ")
    assert re.search(message, err[0])
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_cli_writes_all_three_files_or_none_when_a_folder_cannot_be_written(
    tmp_path, pose, monkeypatch
):
    # The observations go to a folder that cannot be written. Where the tests run as root,
    # which writes anyway, the folder disappears right after the capture is written instead.
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o500)
    if os.access(folder, os.W_OK):
        save = simulate_result.save_capture

        def save_then_lose_the_folder(capture, path):
            written = save(capture, path)
            shutil.rmtree(folder)
            return written

        monkeypatch.setattr(simulate_result, "save_capture", save_then_lose_the_folder)
    out = tmp_path / "s.npz"
    try:
        status = fv(
            "simulate",
            str(SAMPLE_MODELS / "square_extrusion.ifc"),
            "--element",
            SQUARE,
            "--camera",
            str(pose),
            "-o",
            str(out),
            "--obs",
            str(folder / "s.csv"),
        )
    finally:
        if folder.exists():
            folder.chmod(0o700)
    assert status == 2
    left = sorted(p.name for p in tmp_path.rglob("*") if p.name not in {"pose.json", "ro"})
    assert left == []  # no capture, no truth, no temporary file
