"""The add-on's Export Targets and Export Cloud buttons: the as-built robot targets of the panel's
last check, as ``fv check --targets`` writes them, and the registered capture as LAS, LAZ or PLY
in project coordinates, as ``fv export-cloud`` writes it; read back with json, laspy and plyfile
and compared with the library's own results, never written over an input.

The core functions are tested first without Blender (plain sessions, a fake plan); then the
buttons with the bpy module (headless), skipped when it is not installed; then the buttons in
real Bonsai 0.8.1 (bpy 4.2.0), in one session this file runs itself with the Bonsai venv's
python (``tests/bonsai_env.py`` builds the venv once per machine)::

    VENV/bin/python tests/test_addon_exports.py OUT.json

There the rectangle frame (its centre stud 25 mm off) is Bonsai's project; the add-on checks it
and its buttons write the targets and the cloud beside ``OUT.json``, and try to write over
Bonsai's project. Skipped only when the kit ``../shared/bonsai`` is absent.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import traceback
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
RECTANGLE = "0phgXNje1PWPPAgyrtMffC"


# --- inside Bonsai (its venv has no pytest, laspy nor plyfile) -------------------------------


def _bonsai_session(out: Path) -> int:
    import bonsai_session

    home = Path(tempfile.mkdtemp(prefix="fv-bonsai-exports-"))
    try:
        addon = bonsai_session.start(home)
        found = _exports_in_bonsai(addon, out.parent)
    except BaseException:
        found = {"error": traceback.format_exc()}
    out.write_text(json.dumps(found, indent=1, default=bonsai_session._plain))
    shutil.rmtree(home, ignore_errors=True)
    return 0 if "error" not in found else 1


def _exports_in_bonsai(addon, folder: Path) -> dict:
    """The panel's flow on Bonsai's project, then both buttons; what they did, for the tests."""
    import bonsai.tool as bonsai
    import bpy
    from bonsai_session import CAPTURES, SAMPLES

    from fv_bim.targets import as_built_targets, targets_json

    project = folder / "rectangle.ifc"
    shutil.copy(SAMPLES / "rectangle_extrusion.ifc", project)
    bpy.ops.bim.load_project(filepath=str(project))
    scene = bpy.context.scene
    props = scene.framevision
    bpy.ops.fv.open_model()
    props.capture_path = str(CAPTURES / "rectangle_stud_25mm.npz")
    props.obs_path = str(CAPTURES / "rectangle_stud_25mm.obs.csv")
    bpy.ops.fv.load_capture()
    bpy.ops.fv.register()
    props.element_guid = RECTANGLE
    props.tolerance = 0.01
    bpy.ops.fv.check()
    run = addon.tool.session(scene).run
    camera = as_built_targets(run, transform=run.registration.matrix, frame="camera")
    found = {
        "project": bonsai.Ifc.get_path(),
        "capture": props.capture_path,
        "registration": run.registration.to_json(),
        "expected": targets_json(camera, file=run.model_path),
        "refused": {},
    }
    bpy.ops.fv.export_as_built_targets(filepath=str(folder / "targets.json"), frame="camera")
    before = project.read_bytes()
    for button in ("export_as_built_targets", "export_cloud"):
        try:
            getattr(bpy.ops.fv, button)(filepath=str(project))
        except RuntimeError as error:
            found["refused"][button] = str(error)
    found["project_unchanged"] = project.read_bytes() == before
    try:
        bpy.ops.fv.export_cloud(filepath=str(folder / "cloud.ply"))
    except RuntimeError as error:
        found["cloud_error"] = str(error)
    return found


if __name__ == "__main__":  # in Bonsai's venv: the session only
    sys.path.insert(0, str(HERE))
    status = _bonsai_session(Path(sys.argv[1]))
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)

import laspy  # noqa: E402
import plyfile  # noqa: E402
import pytest  # noqa: E402
from conftest import REPO, SAMPLE_MODELS  # noqa: E402

from blender_addon import core  # noqa: E402
from fv_bim.cli import main as fv  # noqa: E402
from fv_bim.model import open_model  # noqa: E402
from fv_bim.targets import as_built_targets  # noqa: E402
from fv_vision.errors import FvError, OutputError  # noqa: E402
from fv_vision.transforms import apply, apply_vector  # noqa: E402

CAPTURES = SAMPLE_MODELS / "captures"
MODEL = SAMPLE_MODELS / "square_extrusion.ifc"
CAPTURE = CAPTURES / "square_ok.npz"
OBSERVATIONS = CAPTURES / "square_ok.obs.csv"
SQUARE = "2wm$rOUkDVYxf97ugwTJKF"
#: A robot base 2 m along x from the project origin, turned 30° about the vertical.
ROBOT_BASE = np.array(
    [
        [np.cos(np.pi / 6), -np.sin(np.pi / 6), 0.0, 2.0],
        [np.sin(np.pi / 6), np.cos(np.pi / 6), 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ]
)


class FakePlan:
    """The plan a session was opened on: only its path matters to the exports."""

    live = False

    def __init__(self, path):
        self.path = str(path)

    def get_path(self):
        return self.path


def _targets_agree(payload: dict, expected) -> None:
    """The targets JSON ``payload`` holds ``expected``'s targets (a ``Targets``), in order."""
    assert payload["frame"] == expected.frame and payload["units"] == "m"
    assert len(payload["points"]) == len(expected.points) > 0
    for written, target in zip(payload["points"], expected.points, strict=True):
        assert written["member"] == target.member and written["index"] == target.index
        assert written["source"] == target.source
        np.testing.assert_allclose(written["xyz"], target.position, atol=1e-9)
        np.testing.assert_allclose(written["approach"], target.approach, atol=1e-9)
        np.testing.assert_allclose(written["axis"], target.axis, atol=1e-9)


def _reference_cloud(tmp_path, registration: dict, suffix: str, *, capture=CAPTURE):
    """``fv export-cloud`` of ``capture`` through ``registration`` (its transform JSON)."""
    transform = tmp_path / "transform.json"
    transform.write_text(json.dumps(registration))
    out = tmp_path / f"reference{suffix}"
    assert fv(["export-cloud", str(capture), "--transform", str(transform), "-o", str(out)]) == 0
    return out


def _ply_xyz(path) -> np.ndarray:
    vertex = plyfile.PlyData.read(str(path))["vertex"]
    return np.stack([vertex["x"], vertex["y"], vertex["z"]], axis=-1)


# --- core, without Blender -------------------------------------------------------------------


@pytest.fixture(scope="module")
def checked_session():
    """The square frame checked from its capture, as the panel's steps do it."""
    session = core.Session()
    session.use_model(open_model(MODEL))
    session.load_capture(CAPTURE)
    session.register(None, OBSERVATIONS)
    session.check([SQUARE], tolerance=0.02)
    return session


def test_core_targets_in_the_camera_frame_are_the_project_ones_seen_from_the_camera(
    checked_session, tmp_path
):
    plan = FakePlan(MODEL)
    in_project = core.export_as_built_targets(checked_session, plan, tmp_path / "p.json")
    in_camera = core.export_as_built_targets(
        checked_session, plan, tmp_path / "c.json", frame="camera"
    )
    matrix = checked_session.registration.matrix
    project = json.loads((tmp_path / "p.json").read_text())["points"]
    camera = json.loads((tmp_path / "c.json").read_text())["points"]
    assert len(project) == len(camera) == len(in_project.points) == len(in_camera.points) > 0
    np.testing.assert_allclose(
        apply(matrix, np.array([p["xyz"] for p in camera])),
        [p["xyz"] for p in project],
        atol=1e-9,
    )
    np.testing.assert_allclose(
        apply_vector(matrix, np.array([p["approach"] for p in camera])),
        [p["approach"] for p in project],
        atol=1e-9,
    )
    # Targets in front of the camera, approached away from it (the face it saw).
    assert all(p["xyz"][2] > 0 and p["approach"][2] > 0 for p in camera)


def test_core_robot_frame_needs_its_base_and_a_bad_base_leaves_the_old_file(
    checked_session, tmp_path
):
    plan, out = FakePlan(MODEL), tmp_path / "targets.json"
    out.write_text("the previous export")
    with pytest.raises(FvError, match="robot base"):
        core.export_as_built_targets(checked_session, plan, out, frame="robot")
    base = tmp_path / "base.json"
    base.write_text('{"matrix": [[1, 0, 0], [0, 1, 0]]}')
    with pytest.raises(FvError, match="base.json"):
        core.export_as_built_targets(checked_session, plan, out, frame="robot", robot_base=base)
    assert out.read_text() == "the previous export"
    with pytest.raises(OutputError, match="overwrite an input"):
        core.export_as_built_targets(checked_session, plan, base, frame="robot", robot_base=base)


def test_core_cloud_refuses_an_input_and_a_format_it_does_not_write(checked_session, tmp_path):
    plan, earlier = FakePlan(MODEL), tmp_path / "earlier.las"
    earlier.write_bytes(b"an input cloud")
    with pytest.raises(OutputError, match="overwrite an input"):
        core.export_cloud(checked_session, plan, earlier, inputs=(earlier,))
    assert earlier.read_bytes() == b"an input cloud"
    with pytest.raises(OutputError, match="expected .las, .laz or .ply"):
        core.export_cloud(checked_session, plan, tmp_path / "cloud.xyz")
    assert not (tmp_path / "cloud.xyz").exists()


def test_core_cloud_of_the_checked_regions_lies_on_the_measured_face(checked_session, tmp_path):
    plan = FakePlan(MODEL)
    whole = core.export_cloud(checked_session, plan, tmp_path / "whole.ply")
    regions = core.export_cloud(checked_session, plan, tmp_path / "regions.ply", regions=True)
    (check,) = checked_session.run.elements
    assert 0 < len(regions) < len(whole)
    assert len(regions) == (check.region & np.isfinite(checked_session.depth)).sum()
    points = _ply_xyz(tmp_path / "regions.ply")
    corners = check.measured_loops[0]
    centre = corners.mean(axis=0)
    normal = np.linalg.svd(corners - centre)[2][-1]
    assert np.abs((points - centre) @ normal).max() < 0.01


def test_core_exports_need_their_steps_first(tmp_path):
    session, plan = core.Session(), FakePlan(MODEL)
    with pytest.raises(FvError, match="run Check first"):
        core.export_as_built_targets(session, plan, tmp_path / "t.json")
    with pytest.raises(FvError, match="register the capture"):
        core.export_cloud(session, plan, tmp_path / "c.las")
    assert not list(tmp_path.iterdir())


# --- the buttons, with the bpy module ------------------------------------------------------


@pytest.fixture(scope="module")
def bpy():
    return pytest.importorskip(
        "bpy", reason="the bpy module (pip install bpy==5.0.*) is not installed"
    )


@pytest.fixture(scope="module")
def panel(bpy):
    """The square frame opened, loaded, registered and checked from the panel."""
    import blender_addon

    bpy.ops.wm.read_factory_settings(use_empty=True)
    blender_addon.register()
    scene = bpy.context.scene
    props = scene.framevision
    props.model_path = str(MODEL)
    props.capture_path = str(CAPTURE)
    props.obs_path = str(OBSERVATIONS)
    with pytest.raises(RuntimeError, match="Register the capture first"):
        bpy.ops.fv.export_cloud(filepath="/tmp/never-written.las")
    for step in ("open_model", "load_capture", "register"):
        assert getattr(bpy.ops.fv, step)() == {"FINISHED"}
    with pytest.raises(RuntimeError, match="Run Check first"):
        bpy.ops.fv.export_as_built_targets(filepath="/tmp/never-written.json")
    props.element_guid = SQUARE
    assert bpy.ops.fv.check() == {"FINISHED"}
    yield scene
    blender_addon.unregister()


def _session(scene):
    from blender_addon import tool

    return tool.session(scene)


@pytest.mark.parametrize("frame", ["project", "camera", "robot"])
def test_export_targets_writes_the_libraries_as_built_targets(bpy, panel, tmp_path, frame):
    run = _session(panel).run
    base = tmp_path / "robot_base.json"
    base.write_text(json.dumps(ROBOT_BASE.tolist()))
    transform = {"project": None, "camera": run.registration.matrix, "robot": ROBOT_BASE}[frame]
    out = tmp_path / "targets.json"
    done = bpy.ops.fv.export_as_built_targets(
        filepath=str(out), frame=frame, robot_base=str(base) if frame == "robot" else ""
    )
    assert done == {"FINISHED"}
    payload = json.loads(out.read_text())
    _targets_agree(payload, as_built_targets(run, transform=transform, frame=frame))
    assert payload["file"] == str(MODEL)
    assert {p["source"] for p in payload["points"]} == {"measured"}


def test_export_targets_refuses_the_model_and_leaves_it_untouched(bpy, panel):
    model = panel.framevision.model_path
    before = open(model, "rb").read()
    with pytest.raises(RuntimeError, match="overwrite an input"):
        bpy.ops.fv.export_as_built_targets(filepath=model)
    assert open(model, "rb").read() == before


def test_export_targets_in_the_robot_frame_without_a_base_is_one_sentence(bpy, panel, tmp_path):
    with pytest.raises(RuntimeError) as error:
        bpy.ops.fv.export_as_built_targets(filepath=str(tmp_path / "t.json"), frame="robot")
    message = str(error.value).strip()
    assert "robot base" in message and "Traceback" not in message and "\n" not in message
    assert not (tmp_path / "t.json").exists()


def test_export_cloud_las_and_ply_are_the_clouds_fv_export_cloud_writes(bpy, panel, tmp_path):
    registration = _session(panel).registration
    las, ply = tmp_path / "capture.las", tmp_path / "capture.ply"
    for out in (las, ply):
        assert bpy.ops.fv.export_cloud(filepath=str(out)) == {"FINISHED"}
    ours, theirs = (
        laspy.read(las),
        laspy.read(_reference_cloud(tmp_path, registration.to_json(), ".las")),
    )
    assert len(ours.points) == len(theirs.points) > 100_000
    np.testing.assert_allclose(ours.xyz, theirs.xyz, atol=2e-4)  # a LAS step is 0.1 mm
    np.testing.assert_array_equal(ours.intensity, theirs.intensity)
    reference = _ply_xyz(_reference_cloud(tmp_path, registration.to_json(), ".ply"))
    np.testing.assert_allclose(_ply_xyz(ply), reference, atol=1e-9)
    np.testing.assert_allclose(ours.xyz, reference, atol=1e-4)


def test_export_cloud_laz_of_the_checked_regions(bpy, panel, tmp_path):
    out = tmp_path / "regions.laz"
    assert bpy.ops.fv.export_cloud(filepath=str(out), regions=True) == {"FINISHED"}
    sess = _session(panel)
    (check,) = sess.run.elements
    cloud = laspy.read(out)
    assert len(cloud.points) == (check.region & np.isfinite(sess.depth)).sum()
    lo, hi = check.measured_loops[0].min(axis=0), check.measured_loops[0].max(axis=0)
    assert (cloud.xyz >= lo - 0.02).all() and (cloud.xyz <= hi + 0.02).all()


def test_export_cloud_refuses_the_capture_and_a_name_without_a_format(bpy, panel, tmp_path):
    capture = panel.framevision.capture_path
    before = open(capture, "rb").read()
    with pytest.raises(RuntimeError, match="expected .las, .laz or .ply"):
        bpy.ops.fv.export_cloud(filepath=capture)
    with pytest.raises(RuntimeError, match="expected .las, .laz or .ply"):
        bpy.ops.fv.export_cloud(filepath=str(tmp_path / "cloud"))
    assert open(capture, "rb").read() == before and not list(tmp_path.iterdir())


# --- the buttons in real Bonsai --------------------------------------------------------------


@pytest.fixture(scope="module")
def bonsai(tmp_path_factory) -> tuple[dict, Path]:
    """What the Bonsai session found, and the folder it wrote its exports to."""
    import bonsai_env

    if not (bonsai_env.KIT / "setup.sh").is_file():
        pytest.skip(f"real Bonsai's kit {bonsai_env.KIT} is not present (../shared/bonsai)")
    python = bonsai_env.ensure_venv()
    out = tmp_path_factory.mktemp("bonsai-exports")
    log = out / "session.log"
    with log.open("w") as stream:
        status = subprocess.run(
            [str(python), str(Path(__file__)), str(out / "found.json")],
            stdout=stream,
            stderr=subprocess.STDOUT,
            cwd=out,
            env=dict(os.environ, PYTHONPATH=str(REPO)),
            timeout=600,
        ).returncode
    found = out / "found.json"
    if not found.exists():
        pytest.fail(f"the Bonsai session ended with {status}:\n{log.read_text()[-3000:]}")
    results = json.loads(found.read_text())
    if "error" in results:
        pytest.fail(f"the Bonsai session failed:\n{results['error']}")
    return results, out


def test_bonsai_export_targets_writes_the_checks_as_built_targets(bonsai):
    found, folder = bonsai
    payload = json.loads((folder / "targets.json").read_text())
    expected = found["expected"]
    assert payload["frame"] == "camera" and payload["file"] == found["project"]
    assert len(payload["points"]) == len(expected["points"]) > 0
    for written, wanted in zip(payload["points"], expected["points"], strict=True):
        assert (written["member"], written["index"]) == (wanted["member"], wanted["index"])
        np.testing.assert_allclose(written["xyz"], wanted["xyz"], atol=1e-9)
        np.testing.assert_allclose(written["approach"], wanted["approach"], atol=1e-9)


def test_bonsai_exports_refuse_bonsais_project(bonsai):
    found, _ = bonsai
    assert found["project_unchanged"]
    assert "overwrite an input" in found["refused"]["export_as_built_targets"]
    assert "expected .las, .laz or .ply" in found["refused"]["export_cloud"]


def test_bonsai_export_cloud_is_the_cloud_fv_export_cloud_writes(bonsai, tmp_path):
    found, folder = bonsai
    error = found.get("cloud_error", "")
    if "No module named" in error:
        pytest.skip(f"Blender's Python in the Bonsai venv cannot write clouds: {error}")
    assert not error
    reference = _reference_cloud(tmp_path, found["registration"], ".ply", capture=found["capture"])
    np.testing.assert_allclose(_ply_xyz(folder / "cloud.ply"), _ply_xyz(reference), atol=1e-9)
