"""Check reports: the JSON's keys and values, and the HTML page as a person sees it.

The run is built from real parts: the sample plan (sample_models/), its planned face
(fv_bim.faces), a simulated D455 capture of the frame moved by a known as-built deviation
(fv_vision.sim), and the camera→project transform that the nominal pose implies.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import math
import re
from pathlib import Path

import cv2
import numpy as np
import pytest
from _chromium import require_chromium, screenshot
from conftest import SAMPLE_MODELS

from fv_bim.deviation import measure_deviation
from fv_bim.dread import trace_element
from fv_bim.faces import frame_face, frame_members
from fv_bim.model import open_model, placement_matrix
from fv_bim.report import (
    REPORT_VERSION,
    format_run,
    report_json,
    write_report_html,
    write_report_json,
)
from fv_bim.report_html import COLORS, VERDICT_COLORS, plan_view_svg
from fv_bim.results import CheckRun, Deviation, ElementCheck, Registration
from fv_bim.writeback import PSET_ALL_LENGTHS
from fv_vision.errors import FvError, OutputError
from fv_vision.sim import paper_frame, pose_facing, simulate_capture

WHEN = datetime.datetime(2026, 12, 13, 11, 30, tzinfo=datetime.UTC)
MODELS = {"square": "square_extrusion.ifc", "rectangle": "rectangle_extrusion.ifc"}
PSET_FIELDS = (
    *PSET_ALL_LENGTHS,
    "RotationInPlane",
    "WithinTolerance",
    "Verdict",
    "Coverage",
    "MatchedVertices",
    "PlannedVertices",
    "CaptureSource",
    "Method",
    "CheckedAt",
)
RESIDUALS = {"S1": 0.0012, "S2": 0.0019, "S3": 0.0011, "S4": 0.0021, "S5": 0.0987}


def deviation(planned, measured, tolerance) -> Deviation:
    distances = np.linalg.norm(measured - planned, axis=1)
    return Deviation(
        hausdorff=float(distances.max()),
        mean=float(distances.mean()),
        rms=float(np.sqrt(np.mean(distances**2))),
        offset=(measured - planned).mean(axis=0),
        tolerance=tolerance,
        registration_rms=0.0016,
        matched_vertices=len(planned),
        capture_source="square_1m.npz",
        method="FrameVision plane-growing",
        checked_at=WHEN,
    )


def local_deviation(shift, roll_deg) -> np.ndarray:
    """(4, 4) in the frame's plane: a roll about its centre, then a shift (metres)."""
    c, s = math.cos(math.radians(roll_deg)), math.sin(math.radians(roll_deg))
    move = np.eye(4)
    move[:2, :2] = [[c, -s], [s, c]]
    move[:3, 3] = (*shift, 0.0)
    return move


def frame_run(
    name="square",
    *,
    shift=(0.012, 0.0),
    roll_deg=0.0,
    member_shift=None,
    tolerance=0.02,
    distance=1.5,
) -> CheckRun:
    """A check of a sample frame whose as-built is the plan moved by ``shift`` and ``roll_deg``.

    ``member_shift`` moves the first member by that much more (its own figures only).
    """
    path = SAMPLE_MODELS / MODELS[name]
    model = open_model(path)
    frame = model.file.by_type("IfcElementAssembly")[0]
    shape = paper_frame(name)
    width, height = np.ptp(shape.outer, axis=0)
    # Simulator's frame plane (x right, y up, z to the camera) → the model's frame frame.
    local_to_frame = np.array(
        [[1, 0, 0, width / 2], [0, 0, -1, 0], [0, 1, 0, height / 2], [0, 0, 0, 1.0]]
    )
    local_to_project = placement_matrix(model, frame) @ local_to_frame
    nominal = pose_facing(distance)
    camera_to_project = local_to_project @ np.linalg.inv(nominal)
    moved = local_deviation(shift, roll_deg)
    as_built = local_to_project @ moved @ np.linalg.inv(local_to_project)
    scene = simulate_capture(shape, nominal @ moved, frames=2, seed=3)
    registration = Registration(camera_to_project, 0.0016, dict(RESIDUALS), rejected=("S5",))
    intrinsics = scene.capture.intrinsics

    face = frame_face(model, frame, toward=camera_to_project[:3, 3] - local_to_project[:3, 3])
    planned_loops = (face.outer, *face.holes)
    measured_loops = tuple(
        registration.to_project(loop) for loop in (scene.truth_outer, *scene.truth_holes)
    )
    planned = np.vstack(planned_loops)
    candidates = np.vstack(measured_loops)
    nearest = np.linalg.norm(planned[:, None] - candidates[None], axis=2).argmin(axis=1)
    measured = candidates[nearest]
    pixels = lambda loops: tuple(intrinsics.project(registration.to_camera(loop)) for loop in loops)  # noqa: E731

    members = []
    for index, member in enumerate(m for m in frame_members(model, frame) if m.is_a("IfcMember")):
        points = trace_element(model, member).points
        on_face = points[np.abs(points @ face.normal + face.d) < 1e-6]
        member_measured = on_face @ as_built[:3, :3].T + as_built[:3, 3]
        if index == 0 and member_shift is not None:
            member_measured = member_measured + face.axes[0] * member_shift
        members.append(
            ElementCheck(
                member.GlobalId,
                "IfcMember",
                member.Name,
                deviation(on_face, member_measured, tolerance),
                planned=on_face,
                measured=member_measured,
                face_origin=face.origin,
                face_axes=face.axes,
            )
        )
    seed = tuple(
        int(round(c))
        for c in intrinsics.project((nominal @ [0.0, -height / 2 + 0.045, 0.0, 1.0])[:3])
    )
    check = ElementCheck(
        frame.GlobalId,
        "IfcElementAssembly",
        frame.Name,
        deviation(planned, measured, tolerance),
        planned=planned,
        measured=measured,
        planned_loops=planned_loops,
        measured_loops=measured_loops,
        planned_px=pixels(planned_loops),
        measured_px=pixels(measured_loops),
        seed=seed,
        face_origin=face.origin,
        face_axes=face.axes,
        members=tuple(members),
    )
    depth = scene.capture.depth[0] * scene.capture.depth_scale
    depth[scene.capture.depth[0] == 0] = np.nan
    return CheckRun(
        str(path),
        "sample_models/captures/square_1m.npz",
        registration,
        depth,
        (check,),
        tolerance,
        WHEN,
    )


@pytest.fixture(scope="module")
def failing_run() -> CheckRun:
    """The square frame 12 mm right as built, one rail a further 15 mm: the rail fails."""
    return frame_run(shift=(0.012, 0.0), member_shift=0.015)


@pytest.fixture(scope="module")
def passing_run() -> CheckRun:
    return frame_run(shift=(0.004, -0.002))


def test_fixture_is_consistent(failing_run):
    """The as-built seen by the simulator is the planned face moved by 12 mm along the frame."""
    check = failing_run.elements[0]
    assert check.deviation.hausdorff == pytest.approx(0.012, abs=1e-9)
    assert check.members[0].deviation.hausdorff == pytest.approx(0.027, abs=1e-9)
    assert check.planned_px[0].shape == (4, 2)


def test_json_has_one_entry_per_checked_element_with_the_pset_fields(failing_run, tmp_path):
    report = report_json(failing_run, inputs=("stakes.csv", "obs.csv"))

    check = failing_run.elements[0]
    assert report["version"] == REPORT_VERSION and report["units"] == "m"
    assert report["inputs"] == [
        failing_run.model_path,
        failing_run.capture_path,
        "stakes.csv",
        "obs.csv",
    ]
    assert report["passed"] is False and report["tolerance"] == 0.02
    assert report["summary"] == {
        "elements": 5,
        "within_tolerance": 4,
        "verdicts": {"PASS": 4, "FAIL": 1, "INCONCLUSIVE": 0, "NOT_MEASURED": 0},
    }
    entries = report["elements"]
    assert [e["global_id"] for e in entries] == [
        check.global_id,
        *(m.global_id for m in check.members),
    ]
    for entry in entries:
        assert set(entry) == {"global_id", "ifc_class", "name", "part_of", "reason", *PSET_FIELDS}
    assert entries[0]["part_of"] is None and entries[0]["ifc_class"] == "IfcElementAssembly"
    assert {e["part_of"] for e in entries[1:]} == {check.global_id}
    assert entries[0]["HausdorffDistance"] == pytest.approx(0.012, abs=1e-9)
    assert entries[0]["OffsetX"] == pytest.approx(0.012 * 0.866025, abs=1e-6)
    assert entries[1]["WithinTolerance"] is False and entries[2]["WithinTolerance"] is True
    registration = report["registration"]
    assert registration["rejected"] == ["S5"] and registration["residuals"] == RESIDUALS
    assert np.allclose(registration["matrix"], failing_run.registration.matrix)

    out = write_report_json(failing_run, tmp_path / "r.json", inputs=("stakes.csv", "obs.csv"))
    assert json.loads(out.read_text()) == report


def test_json_refuses_inputs_missing_folders_and_nan(failing_run, tmp_path):
    with pytest.raises(OutputError, match="overwrite an input"):
        write_report_json(failing_run, failing_run.model_path)
    with pytest.raises(OutputError, match="does not exist"):
        write_report_html(failing_run, tmp_path / "nowhere" / "r.html")
    check = failing_run.elements[0]
    broken = CheckRun(
        "m.ifc",
        "c.npz",
        Registration(np.eye(4), math.nan, {}),
        failing_run.depth,
        (check,),
        0.02,
        WHEN,
    )
    with pytest.raises(FvError, match="registration"):
        write_report_json(broken, tmp_path / "r.json")
    assert list(tmp_path.iterdir()) == []


def test_html_is_one_self_contained_page(failing_run, tmp_path):
    page = write_report_html(failing_run, tmp_path / "r.html").read_text()

    assert list(tmp_path.iterdir()) == [tmp_path / "r.html"]
    references = re.findall(r'(?:src|href)\s*=\s*"([^"]*)"', page)
    assert references and all(r.startswith(("data:image/png;base64,", "#")) for r in references)
    assert not re.search(r"https?:|<link|<script|@import|url\((?!#)", page)
    assert "FAIL: 1 of 5 checked elements beyond ±20.0 mm" in page
    check = failing_run.elements[0]
    for checked in (check, *check.members):
        assert checked.global_id in page
    assert page.count('class="plan"') == 1 and page.count('class="depth"') == 1


def test_plan_view_states_exaggeration_only_when_needed(failing_run, passing_run):
    check = failing_run.elements[0]
    small = frame_run(shift=(0.001, 0.0)).elements[0]
    big = frame_run(shift=(0.05, 0.0)).elements[0]

    assert "arrows ×2" in plan_view_svg(check, tolerance=0.02)  # the rail's 27 mm
    assert "arrows ×10" in plan_view_svg(passing_run.elements[0], tolerance=0.02)
    assert "arrows ×50" in plan_view_svg(small, tolerance=0.02)
    assert "same scale" in plan_view_svg(big, tolerance=0.02)
    svg = plan_view_svg(check, tolerance=0.01)  # 12 mm and the rail's 27 mm: all beyond, red
    assert svg.count(f'fill="{COLORS["within"]}"') == 0
    every = len(check.planned) + own_vertices(check, check.members[0])
    assert svg.count(f'fill="{COLORS["beyond"]}"') == every
    svg = plan_view_svg(big, tolerance=0.02)
    every = len(big.planned) + sum(own_vertices(big, m) for m in big.members)
    assert svg.count(f'fill="{COLORS["beyond"]}"') == every


def own_vertices(check, member) -> int:
    """How many of a member's vertices are not vertices of the element (those get own arrows)."""
    gaps = np.linalg.norm(member.planned[:, None] - check.planned[None], axis=2).min(axis=1)
    return int((gaps > 1e-3).sum())


def banner_colour(png: Path) -> np.ndarray:
    image = cv2.cvtColor(cv2.imread(str(png)), cv2.COLOR_BGR2RGB)
    assert image.shape[:2] == (1600, 1200)
    assert image.std() > 40.0, "the screenshot is blank"
    return np.median(image[5:20, 600:1190].reshape(-1, 3), axis=0)


@pytest.mark.parametrize("verdict", ["fail", "pass"])
def test_chromium_shows_the_banner_and_the_pictures(request, verdict, tmp_path):
    require_chromium()
    run = request.getfixturevalue(f"{verdict}ing_run")
    page = write_report_html(run, tmp_path / "r.html")

    png = screenshot(page, tmp_path / "r.png")

    expected = {"fail": (0xC6, 0x28, 0x28), "pass": (0x1A, 0x7F, 0x37)}[verdict]
    assert np.abs(banner_colour(png) - expected).max() <= 3
    hsv = cv2.cvtColor(cv2.imread(str(png))[150:], cv2.COLOR_BGR2HSV)
    colourful = (hsv[..., 1] > 120) & (hsv[..., 2] > 60)
    assert colourful.sum() > 100_000, "the depth picture is not on the page"


def test_the_terminal_table_reads_each_state_the_html_and_add_on_show(failing_run):
    # The rail is 27 mm off against 20 mm: beyond the tolerance, within twice it ("near").
    table = format_run(failing_run).splitlines()
    rail = failing_run.elements[0].members[0]
    (row,) = [line for line in table if f"IfcMember {rail.name}" in line]
    assert row.rstrip().endswith("NO (up to twice the tolerance)")
    assert rail.global_id in row
    # The frame's own corners pass, but it is not built right: its row says which member fails.
    frame = failing_run.elements[0]
    assert frame.deviation.verdict == "PASS"
    (row,) = [line for line in table if "IfcElementAssembly" in line]
    assert frame.global_id in row and row.rstrip().endswith(f"NO: member {rail.name} beyond")
    assert table[-1].startswith("FAIL: 1 of 5")


def _unseen(check: ElementCheck, reason: str) -> ElementCheck:
    """``check`` with nothing of it measured (all its planned vertices occluded)."""
    dev = measure_deviation(
        np.zeros((0, 3)),
        np.zeros((0, 3)),
        tolerance=check.deviation.tolerance,
        registration_rms=check.deviation.registration_rms,
        capture_source="scan.npz",
        checked_at=WHEN,
        planned_vertices=len(check.planned),
        reason=reason,
    )
    return dataclasses.replace(check, deviation=dev, planned=dev_empty, measured=dev_empty)


dev_empty = np.zeros((0, 3))


def test_an_element_not_measured_has_no_figures_a_reason_and_does_not_pass(passing_run, tmp_path):
    frame = passing_run.elements[0]
    hidden = _unseen(frame.members[0], "occluded")
    run = dataclasses.replace(
        passing_run, elements=(dataclasses.replace(frame, members=(hidden, *frame.members[1:])),)
    )
    assert passing_run.passed and not run.passed
    entry = report_json(run)["elements"][1]
    assert entry["Verdict"] == "NOT_MEASURED" and entry["reason"] == "occluded"
    assert entry["HausdorffDistance"] is None and entry["OffsetX"] is None
    assert entry["MatchedVertices"] == 0 and entry["PlannedVertices"] == len(
        frame.members[0].planned
    )
    assert report_json(run)["summary"]["verdicts"]["NOT_MEASURED"] == 1
    row = next(line for line in format_run(run).splitlines() if f"IfcMember {hidden.name}" in line)
    assert row.rstrip().endswith("not measured (occluded)") and " nan" not in row
    assert "not measured" in format_run(run).splitlines()[-1]
    page = write_report_html(run, tmp_path / "r.html").read_text()
    text = re.sub(r"base64,[^\"]+", "", page)  # the embedded depth image's bytes
    assert "NOT MEASURED" in text and "occluded" in text and "nan" not in text.lower()


def test_html_colours_follow_the_verdict_and_an_assembly_fails_by_its_member(failing_run):
    page = re.sub(r"base64,[^\"]+", "", write_report_html_text(failing_run))
    frame = failing_run.elements[0]
    rail = frame.members[0]
    assert frame.deviation.verdict == "PASS" and rail.deviation.verdict == "FAIL"
    rows = re.findall(r"<tr class=\"(?:assembly|member)\">.*?</tr>", page)
    (frame_row,) = [r for r in rows if frame.global_id in r]
    assert 'class="pill bad">fail' in frame_row and f"member {rail.name}" in frame_row
    (rail_row,) = [r for r in rows if rail.global_id in r]
    # 27 mm against 20 mm: red like its "fail", never the amber kept for inconclusive.
    assert f"color:{VERDICT_COLORS['FAIL']}" in rail_row and "#b26a00" not in rail_row
    assert "Elevation seen from the camera" in page and "Plan view" not in page
    assert "project axes" in page


def write_report_html_text(run) -> str:
    import tempfile

    with tempfile.TemporaryDirectory() as folder:
        return write_report_html(run, Path(folder) / "r.html").read_text()


_PROBE = """<pre id="fv-layout"></pre><script>
const out = [];
for (const svg of document.querySelectorAll('svg.plan')) {
  const f = svg.getBoundingClientRect();
  const boxes = [...svg.querySelectorAll('text')].map(t => {
    const r = t.getBoundingClientRect();
    return [t.textContent, r.left, r.top, r.right, r.bottom];
  });
  out.push({frame: [f.left, f.top, f.right, f.bottom], boxes});
}
document.getElementById('fv-layout').textContent = JSON.stringify(out);
</script>"""


def text_layout(page: Path, tmp_path: Path) -> list[dict]:
    """Every text box of each elevation as Chromium lays it out (CSS pixels)."""
    import subprocess

    binary = require_chromium()
    probe = tmp_path / "probe.html"
    probe.write_text(page.read_text().replace("</body>", _PROBE + "</body>"))
    done = subprocess.run(
        [
            str(binary),
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            f"--user-data-dir={tmp_path / 'profile'}",
            "--window-size=1400,2000",
            "--dump-dom",
            probe.as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    found = re.search(r'<pre id="fv-layout">(.*?)</pre>', done.stdout, re.S)
    assert found, done.stderr[-2000:]
    return json.loads(found.group(1).replace("&quot;", '"').replace("&amp;", "&"))


@pytest.fixture(scope="module")
def stud_wall_page(tmp_path_factory):
    """The bundled stud wall turned 2° in its plane, checked as fv check does."""
    from fv_bim.check import check_files

    _, run = check_files(
        SAMPLE_MODELS / "stud_wall_mm.ifc",
        SAMPLE_MODELS / "captures" / "stud_wall_rotated_2deg.npz",
        elements=["3zMXg0jFrK8ARQvKAY0Kx4"],
    )
    return write_report_html(run, tmp_path_factory.mktemp("wall") / "wall.html")


def test_the_stud_wall_page_states_its_2_degree_turn(stud_wall_page):
    page = stud_wall_page.read_text()
    (turn,) = re.findall(r"turned <b>([+-]\d+\.\d+)°</b>", page)
    assert abs(float(turn)) == pytest.approx(2.0, abs=0.15)
    names = re.findall(r'class="member"[^>]*>([^<]+)</text>', page)
    assert sorted(names) == ["bottom plate", "stud 1", "stud 2", "stud 3", "stud 4", "top plate"]
    assert "element axes" in page


def test_chromium_lays_out_no_label_over_another_and_none_clipped(stud_wall_page, tmp_path):
    (elevation,) = text_layout(stud_wall_page, tmp_path)
    x0, y0, x1, y1 = elevation["frame"]
    boxes = elevation["boxes"]
    assert len(boxes) > 20  # 16 vertex labels, 6 member names, scale bars, axes
    for text, left, top, right, bottom in boxes:
        assert x0 - 0.5 <= left and right <= x1 + 0.5 and y0 - 0.5 <= top and bottom <= y1 + 0.5, (
            f"{text!r} is clipped"
        )
    for i, (a, *box_a) in enumerate(boxes):
        for b, *box_b in boxes[i + 1 :]:
            wide = min(box_a[2], box_b[2]) - max(box_a[0], box_b[0])
            tall = min(box_a[3], box_b[3]) - max(box_a[1], box_b[1])
            assert wide <= 1 or tall <= 1, f"{a!r} overlaps {b!r}"
