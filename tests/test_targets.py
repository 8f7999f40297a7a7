"""Robot target points and ``fv targets``: where they lie, in which frame, and bad input."""

from __future__ import annotations

import csv
import json
import re
import shlex

import numpy as np
import pytest
import shapely
from conftest import REPO, SAMPLE_MODELS, shared_data

from fv_bim.cli import main
from fv_bim.model import open_model
from fv_bim.register import read_transform
from fv_bim.targets import target_points
from fv_samples import make_samples
from fv_vision.errors import FvError

SQUARE = SAMPLE_MODELS / "square_extrusion.ifc"
SQUARE_GUID = make_samples.guid_for("square_extrusion", "assembly")
TO_FRAME = np.linalg.inv(make_samples.frame_to_project())


def _local(points: np.ndarray) -> np.ndarray:
    return points @ TO_FRAME[:3, :3].T + TO_FRAME[:3, 3]


def _by_member(targets) -> dict[str, np.ndarray]:
    out: dict[str, list] = {}
    for point in targets.points:
        out.setdefault(point.name, []).append(point.position)
    return {name: np.array(points) for name, points in out.items()}


def test_square_targets_run_along_the_centre_lines_edge_in_from_the_ends():
    targets = target_points(open_model(SQUARE), SQUARE_GUID)
    members = {name: _local(p) for name, p in _by_member(targets).items()}
    assert sorted(members) == ["bottom rail", "stud 1", "stud 2", "top rail"]
    rail = members["bottom rail"]
    np.testing.assert_allclose(rail[:, [1, 2]], [[0.0, 0.0445]] * len(rail), atol=1e-9)
    assert rail[0, 0] == pytest.approx(0.02) and rail[-1, 0] == pytest.approx(0.78)
    stud = members["stud 1"]
    np.testing.assert_allclose(stud[:, 0], 0.0445, atol=1e-9)
    assert stud[0, 2] == pytest.approx(0.089 + 0.02) and stud[-1, 2] == pytest.approx(0.711 - 0.02)
    for points in members.values():
        steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
        assert steps.max() <= 0.15 + 1e-12 and np.ptp(steps) < 1e-9
    assert len(targets.points) == 2 * 7 + 2 * 5
    assert [p.index for p in targets.points if p.name == "stud 2"] == [0, 1, 2, 3, 4]


def test_targets_lie_on_the_seen_face():
    model = open_model(SAMPLE_MODELS / "pentagon_brep.ifc")
    targets = target_points(model, make_samples.guid_for("pentagon_brep", "assembly"), spacing=0.1)
    face = targets.face
    np.testing.assert_allclose(targets.positions @ face.normal + face.d, 0.0, atol=1e-9)
    inside = shapely.contains_xy(face.polygon, *face.to_plane(targets.positions).T)
    assert inside.all() and len(targets.points) > 15
    assert {p.face for p in targets.points} == {targets.face_index}


def test_stud_wall_targets_come_out_in_metres():
    model = open_model(SAMPLE_MODELS / "stud_wall_mm.ifc")
    targets = target_points(model, make_samples.guid_for("stud_wall_mm", "assembly"), spacing=0.6)
    studs = _local(_by_member(targets)["stud 2"])
    np.testing.assert_allclose(studs[:, 0], 0.4, atol=1e-9)
    assert studs[0, 2] == pytest.approx(0.058) and studs[-1, 2] == pytest.approx(2.342)


def test_an_edge_longer_than_half_a_member_skips_it():
    targets = target_points(open_model(SQUARE), SQUARE_GUID, edge=0.35)
    assert {p.name for p in targets.points} == {"bottom rail", "top rail"}
    assert len(targets.skipped) == 2 and "shorter than twice the edge" in targets.skipped[0][1]


def _camera_pose(distance: float) -> np.ndarray:
    """Camera -> project for a camera ``distance`` in front of the square's centre, facing it."""
    c, s = np.cos(np.radians(30)), np.sin(np.radians(30))
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2] = [c, s, 0], [0, 0, -1], [-s, c, 0]
    pose[:3, 3] = make_samples.frame_to_project()[:3] @ [0.4, -distance, 0.4, 1.0]
    return pose


def test_a_transform_gives_targets_in_the_camera_frame_facing_it():
    model = open_model(SQUARE)
    project = target_points(model, SQUARE_GUID)
    pose = _camera_pose(2.0)
    camera = target_points(model, SQUARE_GUID, transform=pose, frame="camera")
    assert camera.frame == "camera"
    back = camera.positions @ pose[:3, :3].T + pose[:3, 3]
    np.testing.assert_allclose(back, project.positions, atol=1e-9)
    np.testing.assert_allclose(camera.positions[:, 2], 2.0, atol=1e-9)
    np.testing.assert_allclose(camera.normal, [0, 0, -1], atol=1e-9)


def test_a_camera_behind_the_frame_gets_the_back_face():
    behind = _camera_pose(-2.0)
    behind[:3, [0, 2]] *= -1  # turned round about its (vertical) y axis
    targets = target_points(open_model(SQUARE), SQUARE_GUID, transform=behind, frame="camera")
    np.testing.assert_allclose(targets.positions[:, 2], 2.0 - 0.038, atol=1e-9)
    np.testing.assert_allclose(targets.normal, [0, 0, -1], atol=1e-9)


def test_dds_cad_frame_targets_on_every_member():
    model = open_model(
        shared_data("ifc/IOSfiles_539--rotated-studs--minimal-reproducible--augmented.ifc")
    )
    (assembly,) = model.file.by_type("IfcElementAssembly")
    targets = target_points(model, assembly, toward=np.array([0.0, -1.0, 0.0]))
    assert len({p.member for p in targets.points}) == 12
    np.testing.assert_allclose(targets.positions[:, 1], 1.550009782764902, atol=1e-9)


@pytest.mark.parametrize(
    "payload",
    [
        lambda m: {"matrix": m, "rms": 0.001, "residuals": {}, "rejected": []},
        lambda m: m,
    ],
)
def test_read_transform_reads_register_json_and_plain_lists(tmp_path, payload):
    matrix = _camera_pose(1.5)
    path = tmp_path / "t.json"
    path.write_text(json.dumps(payload(matrix.tolist())))
    np.testing.assert_allclose(read_transform(path).matrix, matrix)


def test_a_similarity_from_fv_register_gives_targets_at_the_same_places(tmp_path):
    # fv register --similarity writes a scaled rotation; targets in that frame, carried back
    # through it, land where the rigid frame's targets land.
    model = open_model(SQUARE)
    (frame,) = model.file.by_type("IfcElementAssembly")
    pose = _camera_pose(1.5)
    scaled = pose.copy()
    scaled[:3, :3] *= 1.002
    path = tmp_path / "similar.json"
    path.write_text(json.dumps({"matrix": scaled.tolist(), "rms": 0.001, "scale": 1.002}))
    similar = target_points(model, frame, transform=read_transform(path).matrix, frame="camera")
    rigid = target_points(model, frame, transform=pose, frame="camera")
    back = similar.positions @ scaled[:3, :3].T + scaled[:3, 3]
    np.testing.assert_allclose(back, rigid.positions @ pose[:3, :3].T + pose[:3, 3], atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(similar.normal), 1.0, atol=1e-12)


@pytest.mark.parametrize(
    "text",
    [
        "{not json",
        '{"matrix": [[1, 0], [0, 1]]}',
        '{"rms": 1}',
        "[[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]",
        "[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,1,1]]",
        '"matrix"',
    ],
)
def test_read_transform_refuses_malformed_transforms(tmp_path, text):
    path = tmp_path / "t.json"
    path.write_text(text)
    with pytest.raises(FvError, match="t.json"):
        read_transform(path)


def test_bad_spacing_and_edge_are_refused():
    model = open_model(SQUARE)
    for options in ({"spacing": 0.0}, {"spacing": -1.0}, {"spacing": float("nan")}, {"edge": -0.1}):
        with pytest.raises(FvError):
            target_points(model, SQUARE_GUID, **options)


def _run(capsys, *argv: str) -> tuple[int, str, str]:
    status = main(list(argv))
    captured = capsys.readouterr()
    return status, captured.out, captured.err


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--element", "0000000000000000000000"], "no element has GlobalId"),
        (
            ["--element", make_samples.guid_for("square_extrusion", "stake/S1")],
            "no members with a body",
        ),
        (["--element", SQUARE_GUID, "--spacing", "0"], "--spacing"),
        (["--element", SQUARE_GUID, "--edge", "-1"], "--edge"),
        (["--element", SQUARE_GUID, "--toward", "1,2"], "--toward"),
        (
            ["--element", SQUARE_GUID, "--transform", "missing.json"],
            "no such file; expected a transform JSON",
        ),
    ],
)
def test_cli_bad_input_is_one_sentence_and_exit_2(capsys, argv, message):
    status, out, err = _run(capsys, "targets", str(SQUARE), *argv)
    assert status == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("error: ") and message in err


def test_cli_refuses_a_missing_model(capsys, tmp_path):
    status, _, err = _run(capsys, "targets", str(tmp_path / "none.ifc"), "--element", SQUARE_GUID)
    assert status == 2 and "no such file" in err


def test_cli_writes_the_json_it_prints(capsys, tmp_path):
    out_path = tmp_path / "targets.json"
    status, out, _ = _run(
        capsys, "targets", str(SQUARE), "--element", SQUARE_GUID, "--json", str(out_path)
    )
    assert status == 0
    payload = json.loads(out_path.read_text())
    assert payload["element"] == SQUARE_GUID and payload["units"] == "m"
    assert len(payload["points"]) == 24 == len(out.strip().splitlines()) - 2
    first = out.splitlines()[1].split()
    assert first[0] == payload["points"][0]["member"]
    assert [float(v) for v in first[-3:]] == pytest.approx(payload["points"][0]["xyz"], abs=5e-5)


def _doc_examples() -> list[tuple[str, list[str]]]:
    text = (REPO / "docs" / "targets.md").read_text()
    blocks = re.findall(r"```console\n(.*?)```", text, flags=re.S)
    examples = []
    for block in blocks:
        command, *output = block.rstrip("\n").splitlines()
        examples.append((command.removeprefix("$ "), output))
    json_block = re.search(r"```json\n(.*?)```", text, flags=re.S).group(1)
    return examples, json_block


def test_docs_example_prints_what_the_doc_shows(capsys, monkeypatch, tmp_path):
    examples, camera_json = _doc_examples()
    assert len(examples) == 2
    (tmp_path / "camera.json").write_text(camera_json)
    monkeypatch.chdir(REPO)
    for command, expected in examples:
        argv = shlex.split(command)
        assert argv[0] == "fv"
        argv = [str(tmp_path / a) if a == "camera.json" else a for a in argv[1:]]
        status, out, err = _run(capsys, *argv)
        assert status == 0, err
        lines = out.rstrip("\n").splitlines()
        if expected[0] == "...":
            expected = expected[1:]
            lines = lines[-len(expected) :]
        assert lines == expected


def test_each_target_is_a_pose_approaching_the_face_along_its_member():
    targets = target_points(open_model(SQUARE), SQUARE_GUID)
    for point in targets.points:
        np.testing.assert_allclose(point.approach, -targets.normal, atol=1e-12)
        assert abs(point.axis @ point.approach) < 1e-12 and point.source == "planned"
    studs = _by_member(targets)["stud 1"]
    stud = next(p for p in targets.points if p.name == "stud 1")
    run = (studs[-1] - studs[0]) / np.linalg.norm(studs[-1] - studs[0])
    np.testing.assert_allclose(stud.axis, run, atol=1e-12)


@pytest.mark.parametrize(
    "payload, option, frame",
    [
        (lambda m: {"matrix": m, "rms": 0.001, "residuals": {}, "rejected": []}, [], "camera"),
        (lambda m: m, [], "robot"),
        (lambda m: m, ["--frame", "camera"], "camera"),
    ],
)
def test_cli_names_the_frame_and_gives_every_vector_in_it(capsys, tmp_path, payload, option, frame):
    pose = _camera_pose(2.0)
    (tmp_path / "t.json").write_text(json.dumps(payload(pose.tolist())))
    out = tmp_path / "targets.json"
    argv = ["--transform", str(tmp_path / "t.json"), *option, "--json", str(out)]
    status, printed, _ = _run(capsys, "targets", str(SQUARE), "--element", SQUARE_GUID, *argv)
    assert status == 0 and printed.rstrip().endswith(f"metres, {frame} frame")
    payload = json.loads(out.read_text())
    project = target_points(open_model(SQUARE), SQUARE_GUID)
    assert payload["frame"] == frame
    for point, planned in zip(payload["points"], project.points, strict=True):
        assert point["source"] == "planned"
        np.testing.assert_allclose(pose[:3, :3] @ point["xyz"] + pose[:3, 3], planned.position)
        np.testing.assert_allclose(pose[:3, :3] @ point["approach"], planned.approach, atol=1e-12)
        np.testing.assert_allclose(pose[:3, :3] @ point["axis"], planned.axis, atol=1e-12)


def test_a_transform_without_a_frame_name_is_refused():
    with pytest.raises(FvError, match='"camera" or "robot"'):
        target_points(open_model(SQUARE), SQUARE_GUID, transform=_camera_pose(2.0))
    status = main(["targets", str(SQUARE), "--element", SQUARE_GUID, "--frame", "robot"])
    assert status == 2


def test_cli_csv_gives_each_pose_in_the_transform_frame(capsys, tmp_path):
    pose = _camera_pose(2.0)
    (tmp_path / "t.json").write_text(json.dumps({"matrix": pose.tolist()}))
    out = tmp_path / "targets.csv"
    argv = ["--element", SQUARE_GUID, "--transform", str(tmp_path / "t.json"), "--csv", str(out)]
    status, _, err = _run(capsys, "targets", str(SQUARE), *argv)
    assert status == 0, err
    with out.open(newline="") as f:
        rows = list(csv.DictReader(f))
    project = target_points(open_model(SQUARE), SQUARE_GUID)
    assert len(rows) == len(project.points)
    for row, planned in zip(rows, project.points, strict=True):
        xyz, approach, axis = (
            np.array([float(row[f"{key}{c}"]) for c in "xyz"]) for key in ("", "approach_", "axis_")
        )
        np.testing.assert_allclose(pose[:3, :3] @ xyz + pose[:3, 3], planned.position, atol=1e-9)
        np.testing.assert_allclose(pose[:3, :3] @ approach, planned.approach, atol=1e-12)
        np.testing.assert_allclose(pose[:3, :3] @ axis, planned.axis, atol=1e-12)
        assert np.linalg.norm(approach) == pytest.approx(1.0) and row["source"] == "planned"
        assert int(row["face"]) == project.face_index
