"""As-built robot targets (``fv check --targets``) and each member's own axes (OffsetAlong,
OffsetAcross, OffsetNormal, RotationInPlane), on the sample captures and simulated checks."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import warnings

import numpy as np
import pytest
from benchmarks.bench_targets import STUD, simulated_check, target_errors
from conftest import SAMPLE_MODELS

from fv_bim.check import check_files
from fv_bim.cli import main
from fv_bim.model import open_model
from fv_bim.targets import (
    DEFAULT_EDGE,
    DEFAULT_GUARD,
    as_built_targets,
    target_points,
    targets_csv,
)
from fv_vision.errors import FvError

CAPTURES = SAMPLE_MODELS / "captures"
RECTANGLE = SAMPLE_MODELS / "rectangle_extrusion.ifc"
RECTANGLE_FRAME = "0phgXNje1PWPPAgyrtMffC"
STUD_WALL = "3zMXg0jFrK8ARQvKAY0Kx4"


def _sample(name: str, model: str, element: str):
    """(model, run, truth) of a bundled sample capture, checked with its observations."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        opened, run = check_files(
            SAMPLE_MODELS / model,
            CAPTURES / f"{name}.npz",
            obs_path=CAPTURES / f"{name}.obs.csv",
            elements=[element],
        )
    return opened, run, json.loads((CAPTURES / f"{name}.truth.json").read_text())


@pytest.fixture(scope="module")
def stud_25mm():
    return _sample("rectangle_stud_25mm", "rectangle_extrusion.ifc", RECTANGLE_FRAME)


def _check(run, global_id: str):
    return next(c for c in run.all_checks if c.global_id == global_id)


def test_targets_follow_the_stud_built_25mm_off(stud_25mm):
    model, run, truth = stud_25mm
    targets = as_built_targets(run)
    errors = [r for r in target_errors(targets, truth) if r["member"] == "stud 2"]
    assert len(errors) == 5 and all(r["source"] == "measured" for r in errors)
    assert max(r["across"] for r in errors) <= 0.003  # on the true as-built centre line
    assert all(r["inside"] and r["end"] >= DEFAULT_EDGE for r in errors)
    # ... and 25 mm from where the plan puts them: the planned targets would miss the line.
    planned = target_points(model, RECTANGLE_FRAME, toward=-targets.points[0].approach)
    moved = [p.position for p in targets.points if p.member == STUD]
    plan = [p.position for p in planned.points if p.member == STUD]
    shifts = np.linalg.norm(np.array(moved) - np.array(plan), axis=1)
    assert np.all(np.abs(shifts - 0.025) < 0.004)


def _planned_as_built(model, targets):
    """The plan's targets with the as-built end distance (edge + guard), by member."""
    planned = target_points(
        model,
        RECTANGLE_FRAME,
        toward=-targets.points[0].approach,
        edge=DEFAULT_EDGE + DEFAULT_GUARD,
    )
    out: dict[str, list] = {}
    for point in planned.points:
        out.setdefault(point.member, []).append(point.position)
    return {member: np.array(points) for member, points in out.items()}


def _split(built: np.ndarray, plan: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(along, across) of each as-built target from its planned one, metres: along the planned
    centre line (positive toward the member's middle) and off it."""
    axis = (plan[-1] - plan[0]) / np.linalg.norm(plan[-1] - plan[0])
    shift = built - plan
    along = shift @ axis
    inward = np.sign((plan.mean(axis=0) - plan) @ axis)
    return along * inward, np.linalg.norm(shift - np.outer(along, axis), axis=1)


def test_members_built_as_planned_keep_their_planned_targets(stud_25mm):
    # The plan says where along the member, the measured edges where across it; only an
    # end target whose measured end came out short is pulled in, by what it came out short.
    model, run, _ = stud_25mm
    targets = as_built_targets(run)
    plan = _planned_as_built(model, targets)
    for member in {p.member for p in targets.points} - {STUD}:
        built = np.array([p.position for p in targets.points if p.member == member])
        assert built.shape == plan[member].shape
        along, across = _split(built, plan[member])
        assert across.max() < 0.003  # the measured edges' error (and the registration's)
        assert np.abs(along[1:-1]).max() < 1e-4  # the projection onto the measured line only
        assert np.all(along[[0, -1]] > -1e-4) and np.all(along[[0, -1]] < DEFAULT_GUARD)


def _left_side_measured_in(run, by: float):
    """``run`` with the frame's left side measured ``by`` metres in from where it was (as if
    the rails had been cut that much short at their left ends), and that side's measured
    line in the face's 2-D frame: (point (2,), unit direction (2,))."""
    frame = run.elements[0]
    x = (frame.planned - frame.face_origin) @ frame.face_axes[0]
    left = np.abs(x - x.min()) < 1e-6
    measured = frame.measured + np.outer(left * by, frame.face_axes[0])
    corners = (measured[left] - frame.face_origin) @ frame.face_axes.T
    side = (corners[0], (corners[1] - corners[0]) / np.linalg.norm(corners[1] - corners[0]))
    return dataclasses.replace(run, elements=(dataclasses.replace(frame, measured=measured),)), side


@pytest.mark.parametrize("short_by, dropped", [(0.03, 0), (0.2, 1)])
def test_targets_beyond_a_measured_end_are_pulled_in_not_left_off_the_member(
    stud_25mm, short_by, dropped
):
    # 30 mm short: the first planned target is pulled in; 200 mm: the first two lie beyond
    # the end, the nearer is pulled in, the other dropped (never two at one place).
    model, run, _ = stud_25mm
    short, (corner, side) = _left_side_measured_in(run, short_by)
    before, after = as_built_targets(run), as_built_targets(short)
    plan = _planned_as_built(model, before)
    frame = run.elements[0]
    for name in ("bottom rail", "top rail"):
        member = next(p.member for p in after.points if p.name == name)
        built = np.array([p.position for p in after.points if p.member == member])
        xy = (built - frame.face_origin) @ frame.face_axes.T
        along = (xy[-1] - xy[0]) / np.linalg.norm(xy[-1] - xy[0])
        # where the rail's centre line meets the measured left side: its measured end
        end = corner + np.cross(xy[0] - corner, along) / np.cross(side, along) * side
        first = (xy - end) @ along
        # every target the edge distance plus the guard in from the measured end, the first
        # pulled in to it, the rest where they were
        assert first.min() >= DEFAULT_EDGE + DEFAULT_GUARD - 1e-9
        assert first[0] == pytest.approx(DEFAULT_EDGE + DEFAULT_GUARD, abs=1e-6)
        assert len(built) == len(plan[member]) - dropped
        unmoved = np.array([p.position for p in before.points if p.member == member])
        np.testing.assert_allclose(built[1:], unmoved[1 + dropped :], atol=1e-4)
        assert np.linalg.norm(np.diff(built, axis=0), axis=1).max() <= before.spacing + 1e-9


def test_the_guard_keeps_the_end_targets_further_in(stud_25mm):
    _, run, _ = stud_25mm
    plain = as_built_targets(run, guard=0.006)
    guarded = as_built_targets(run, guard=0.011)
    first = [p.position for p in plain.points if p.index == 0 and p.member == STUD][0]
    moved = [p.position for p in guarded.points if p.index == 0 and p.member == STUD][0]
    assert np.linalg.norm(moved - first) == pytest.approx(0.005, abs=1e-6)


def test_the_stud_25mm_off_is_25mm_across_it(stud_25mm):
    _, run, _ = stud_25mm
    deviation = _check(run, STUD).deviation
    along, across, normal = deviation.offset_local
    # The stud runs up; across it points left seen from the camera, the shift went right.
    assert across == pytest.approx(-0.025, abs=0.003)
    assert abs(along) < 0.003 and abs(normal) < 0.003
    assert abs(math.degrees(deviation.rotation_in_plane)) < 0.3
    payload = deviation.to_json()
    assert payload["OffsetAcross"] == pytest.approx(across)
    assert payload["RotationInPlane"] == pytest.approx(deviation.rotation_in_plane)


def test_the_wall_turned_2deg_reads_2deg_in_its_plane():
    _, run, _ = _sample("stud_wall_rotated_2deg", "stud_wall_mm.ifc", STUD_WALL)
    wall = run.elements[0].deviation
    assert math.degrees(wall.rotation_in_plane) == pytest.approx(2.0, abs=0.1)
    for member in run.elements[0].members:
        assert math.degrees(member.deviation.rotation_in_plane) == pytest.approx(2.0, abs=0.3)


@pytest.fixture(scope="module")
def turned_stud(tmp_path_factory):
    """A simulated check of the rectangle frame with its centre stud turned 2°."""
    model = open_model(RECTANGLE)
    run, truth = simulated_check(
        model, "stud turned 2°", 3, tmp_path_factory.mktemp("turned"), frames=10
    )
    return model, run, truth


def test_targets_follow_the_stud_turned_2deg(turned_stud):
    _, run, truth = turned_stud
    targets = as_built_targets(run)
    every = target_errors(targets, truth)
    errors = [r for r in every if r["member"] == "stud 2"]
    assert errors and max(r["across"] for r in errors) <= 0.003
    # no target of any member nearer a true end than the edge distance, none off its face
    assert all(r["inside"] and r["end"] >= DEFAULT_EDGE for r in every)
    stud = _check(run, STUD).deviation
    assert math.degrees(stud.rotation_in_plane) == pytest.approx(2.0, abs=0.3)
    axis = next(p.axis for p in targets.points if p.member == STUD)
    planned = next(
        p.axis
        for p in target_points(open_model(RECTANGLE), RECTANGLE_FRAME).points
        if p.member == STUD
    )
    assert math.degrees(math.acos(abs(axis @ planned))) == pytest.approx(2.0, abs=0.3)


def _stud_3_unseen(run):
    """(``run`` with stud 3 not measured (occluded), stud 3's check)."""
    frame = run.elements[0]
    hidden = next(m for m in frame.members if m.name == "stud 3")
    unseen = dataclasses.replace(
        hidden,
        deviation=dataclasses.replace(hidden.deviation, coverage=0.0, reason="occluded"),
    )
    members = tuple(unseen if m is hidden else m for m in frame.members)
    return dataclasses.replace(run, elements=(dataclasses.replace(frame, members=members),)), hidden


def test_a_member_not_measured_gets_its_planned_targets_and_why(stud_25mm):
    model, run, _ = stud_25mm
    run, hidden = _stud_3_unseen(run)
    targets = as_built_targets(run)
    stud = [p for p in targets.points if p.member == hidden.global_id]
    assert stud and {p.source for p in stud} == {"planned"}
    assert {p.reason for p in stud} == {"not measured (occluded)"}
    planned = target_points(model, RECTANGLE_FRAME, toward=-targets.points[0].approach)
    plan = [p.position for p in planned.points if p.member == hidden.global_id]
    np.testing.assert_allclose([p.position for p in stud], plan, atol=1e-9)
    assert {p.source for p in targets.points if p.member != hidden.global_id} == {"measured"}


def test_the_csv_holds_each_pose_and_whether_it_was_measured(stud_25mm):
    _, run, _ = stud_25mm
    run, hidden = _stud_3_unseen(run)
    matrix = run.registration.matrix
    targets = as_built_targets(run, transform=matrix, frame="camera")
    rows = list(csv.DictReader(io.StringIO(targets_csv([targets]))))
    assert len(rows) == len(targets.points)
    for row, point in zip(rows, targets.points, strict=True):
        assert (row["member"], int(row["index"]), row["face"]) == (point.member, point.index, "")
        for key, vector in (("", point.position), ("approach_", point.approach)):
            assert [float(row[f"{key}{c}"]) for c in "xyz"] == vector.tolist()
        assert [float(row[f"axis_{c}"]) for c in "xyz"] == point.axis.tolist()
        assert row["source"] == ("planned" if point.member == hidden.global_id else "measured")
        assert float(row["approach_z"]) > 0.9  # camera frame: into the face, away from it


def _random_rigid(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    matrix = np.eye(4)
    matrix[:3, :3] = q * np.sign(np.linalg.det(q))
    matrix[:3, 3] = rng.uniform(-20, 20, 3)
    return matrix


@pytest.mark.parametrize("frame", ["camera", "robot"])
def test_every_vector_is_in_the_named_frame(stud_25mm, frame):
    _, run, _ = stud_25mm
    project = as_built_targets(run)
    matrix = run.registration.matrix if frame == "camera" else _random_rigid(7)
    other = as_built_targets(run, transform=matrix, frame=frame)
    assert other.frame == frame and project.frame == "project"
    rotation = matrix[:3, :3] / np.cbrt(np.linalg.det(matrix[:3, :3]))
    for mine, theirs in zip(other.points, project.points, strict=True):
        np.testing.assert_allclose(matrix[:3, :3] @ mine.position + matrix[:3, 3], theirs.position)
        np.testing.assert_allclose(rotation @ mine.approach, theirs.approach, atol=1e-12)
        np.testing.assert_allclose(rotation @ mine.axis, theirs.axis, atol=1e-12)
    if frame == "camera":  # the face looks back at the camera: the tool moves away from it
        assert all(p.approach[2] > 0.9 for p in other.points)


def _fv_check(tmp_path, *extra: str) -> list[str]:
    name = "rectangle_stud_25mm"
    return [
        "check",
        str(RECTANGLE),
        str(CAPTURES / f"{name}.npz"),
        "--obs",
        str(CAPTURES / f"{name}.obs.csv"),
        "--element",
        RECTANGLE_FRAME,
        "--out",
        str(tmp_path / "checked.ifc"),
        *extra,
    ]


def test_fv_check_writes_the_targets_json_design_describes(tmp_path, capsys):
    out = tmp_path / "targets.json"
    status = main(_fv_check(tmp_path, "--targets", str(out), "--targets-frame", "camera"))
    # The sample's stud 2 is built 25 mm off: never a pass (FAIL, or INCONCLUSIVE with the
    # hand-picked stakes), and the targets are written all the same.
    assert status == 1, capsys.readouterr().err
    payload = json.loads(out.read_text())
    assert {"file", "element", "frame", "units", "points", "skipped"} <= set(payload)
    assert payload["frame"] == "camera" and payload["units"] == "m"
    assert payload["element"] == RECTANGLE_FRAME
    for point in payload["points"]:
        assert {"member", "name", "index", "xyz", "approach", "axis", "source"} <= set(point)
        assert point["source"] in ("measured", "planned")
        assert np.linalg.norm(point["approach"]) == pytest.approx(1.0)
        assert abs(np.dot(point["approach"], point["axis"])) < 1e-9
    assert {p["name"] for p in payload["points"]} == {
        "bottom rail",
        "top rail",
        "stud 1",
        "stud 2",
        "stud 3",
    }


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--targets-frame", "robot"], "need --targets T.json"),
        (["--targets", "T.json", "--targets-frame", "robot"], "needs --robot-base"),
        (["--targets", "T.json", "--robot-base", "missing.json"], "no such file"),
        (
            ["--targets", "T.json", "--targets-frame", "camera", "--robot-base", "B.json"],
            "--robot-base is for --targets-frame robot",
        ),
    ],
)
def test_fv_check_bad_target_options_are_one_sentence_exit_2(tmp_path, capsys, extra, message):
    extra = [str(tmp_path / a) if a.endswith(".json") else a for a in extra]
    (tmp_path / "B.json").write_text(json.dumps(np.eye(4).tolist()))
    status = main(_fv_check(tmp_path, *extra))
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1 and message in err
    assert not (tmp_path / "checked.ifc").exists() and not (tmp_path / "T.json").exists()


def test_fv_check_will_not_write_targets_over_an_input(tmp_path, capsys):
    status = main(_fv_check(tmp_path, "--targets", str(RECTANGLE)))
    assert status == 2 and "overwrite" in capsys.readouterr().err


def test_a_transform_needs_its_frame_named(stud_25mm):
    _, run, _ = stud_25mm
    with pytest.raises(FvError, match='"camera" or "robot"'):
        as_built_targets(run, transform=np.eye(4))
    with pytest.raises(FvError, match="spacing"):
        as_built_targets(run, spacing=0.0)
