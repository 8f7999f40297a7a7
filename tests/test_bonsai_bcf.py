"""The BCF of a check loaded in real Bonsai 0.8.1's BCF panel (bpy 4.2.0), as a coordinator
opens it: the topics, their element and the capture camera come through.

One Bonsai session, run by this file itself with the Bonsai venv's python (``tests/bonsai_env.py``
builds the venv once per machine)::

    VENV/bin/python tests/test_bonsai_bcf.py OUT.json

In it the rectangle frame (its centre stud 25 mm off) is Bonsai's project; the add-on checks it
against 10 mm and its Export BCF button writes BCF 2.1 and 3.0; Bonsai's ``bim.load_bcf_project``
loads each, and ``bim.activate_bcf_viewpoint`` opens every topic's viewpoint. What Bonsai shows
goes to ``OUT.json`` for the tests here to judge. Skipped only when the kit ``../shared/bonsai``
is absent.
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
VERSIONS = ("2.1", "3.0")


# --- inside Bonsai ---------------------------------------------------------------------------


def _session(out: Path) -> int:
    import bonsai_session

    home = Path(tempfile.mkdtemp(prefix="fv-bonsai-bcf-"))
    try:
        addon = bonsai_session.start(home)
        found = _run_in_bonsai(addon, home)
    except BaseException:
        found = {"error": traceback.format_exc()}
    out.write_text(json.dumps(found, indent=1, default=bonsai_session._plain))
    shutil.rmtree(home, ignore_errors=True)
    return 0 if "error" not in found else 1


def _run_in_bonsai(addon, home: Path) -> dict:
    import bonsai.tool as bonsai
    import bpy
    from bonsai_session import CAPTURES, SAMPLES

    work = home / "work"
    work.mkdir()
    shutil.copy(SAMPLES / "rectangle_extrusion.ifc", work / "rectangle.ifc")
    bpy.ops.bim.load_project(filepath=str(work / "rectangle.ifc"))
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
    georeference = scene.BIMGeoreferenceProperties
    found = {
        "expected": {
            "matrix": run.registration.matrix,
            "verdicts": {c.global_id: c.deviation.verdict for c in run.all_checks},
        },
        "blender_offset": bool(georeference.has_blender_offset),
    }
    for version in VERSIONS:
        path = work / f"issues-{version}.bcf"
        bpy.ops.fv.export_bcf(filepath=str(path), version=version)
        found[version] = _open_topics(bonsai, bpy, scene, path)
    return found


def _open_topics(bonsai, bpy, scene, path: Path) -> dict:
    """Load ``path`` in Bonsai's BCF panel and open each topic's viewpoint."""
    bpy.ops.bim.load_bcf_project(filepath=str(path))
    panel = scene.BCFProperties
    topics = []
    for index, topic in enumerate(panel.topics):
        panel.active_topic_index = index
        shown = {
            "title": topic.title,
            "description": topic.description,
            "type": topic.type,
            "status": topic.status,
            "labels": [label.name for label in topic.labels],
        }
        try:
            with bpy.context.temp_override(**_view_3d(bpy)):  # as from the 3D view's sidebar
                bpy.ops.bim.activate_bcf_viewpoint()
        except RuntimeError as error:
            shown["viewpoint_error"] = str(error)
        else:
            camera = bpy.data.objects["Viewpoint"]
            shown["camera"] = {
                "matrix_world": np.array(camera.matrix_world),
                "angle": camera.data.angle,
                "background": bool(camera.data.background_images),
            }
            selected = [
                bonsai.Ifc.get_entity(obj) for obj in bpy.context.scene.objects if obj.select_get()
            ]
            shown["selected"] = [e.GlobalId for e in selected if e is not None]
            shown["colors"] = {
                element.GlobalId: list(bonsai.Ifc.get_object(element).color)
                for element in bonsai.Ifc.get().by_type("IfcElement")
                if bonsai.Ifc.get_object(element) is not None
            }
        topics.append(shown)
    bpy.ops.bim.unload_bcf_project()
    return {"version": panel.bcf_version, "topics": topics}


def _view_3d(bpy) -> dict:
    window = bpy.context.window_manager.windows[0]
    area = next(a for a in window.screen.areas if a.type == "VIEW_3D")
    region = next(r for r in area.regions if r.type == "WINDOW")
    return {"window": window, "screen": window.screen, "area": area, "region": region}


if __name__ == "__main__":  # in Bonsai's venv, which has no pytest: the session only
    sys.path.insert(0, str(HERE))
    status = _session(Path(sys.argv[1]))
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)

import pytest  # noqa: E402

# --- the tests -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def bonsai(tmp_path_factory) -> dict:
    import bonsai_env
    from conftest import REPO

    if not (bonsai_env.KIT / "setup.sh").is_file():
        pytest.skip(f"real Bonsai's kit {bonsai_env.KIT} is not present (../shared/bonsai)")
    python = bonsai_env.ensure_venv()
    out = tmp_path_factory.mktemp("bonsai-bcf")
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
    return results


def _wanted(bonsai: dict) -> set[str]:
    verdicts = bonsai["expected"]["verdicts"]
    return {g for g, v in verdicts.items() if v in ("FAIL", "INCONCLUSIVE")}


@pytest.mark.parametrize("version", VERSIONS)
def test_bonsai_lists_one_topic_per_element_out_of_tolerance(bonsai, version):
    shown = bonsai[version]
    assert shown["version"] == version[0]  # Bonsai's panel: "2" or "3"
    assert len(shown["topics"]) == len(_wanted(bonsai)) > 0
    for topic in shown["topics"]:
        assert "mm" in topic["title"] and "Hausdorff distance" in topic["description"]
        assert (topic["type"], topic["status"]) == ("Issue", "Open")
        assert "FrameVision" in topic["labels"]


def test_opening_a_2_1_topic_selects_its_element_and_colours_it(bonsai):
    verdicts = bonsai["expected"]["verdicts"]
    colours = {"FAIL": (0xC6, 0x28, 0x28), "INCONCLUSIVE": (0xB2, 0x6A, 0x00)}
    selected = []
    for topic in bonsai["2.1"]["topics"]:
        assert "viewpoint_error" not in topic, topic["viewpoint_error"]
        (global_id,) = topic["selected"]
        selected.append(global_id)
        shown = topic["colors"][global_id]
        assert shown[:3] == pytest.approx([c / 255 for c in colours[verdicts[global_id]]], abs=1e-6)
        assert topic["camera"]["background"]  # the snapshot behind the camera view
    assert sorted(selected) == sorted(_wanted(bonsai))


def test_the_viewpoint_camera_is_the_capture_camera_in_bonsai(bonsai):
    # Bonsai places its "Viewpoint" camera from the BCF camera (through its false origin when
    # it has one; the rectangle sample needs none): at the registered camera, looking along
    # its +z with its -y up.
    assert not bonsai["blender_offset"]
    matrix = np.array(bonsai["expected"]["matrix"])
    for topic in bonsai["2.1"]["topics"]:
        world = np.array(topic["camera"]["matrix_world"])
        assert np.allclose(world[:3, 3], matrix[:3, 3], atol=1e-5)  # Blender's float32
        assert np.allclose(-world[:3, 2], matrix[:3, 2] / np.linalg.norm(matrix[:3, 2]), atol=1e-5)
        assert np.allclose(world[:3, 1], -matrix[:3, 1] / np.linalg.norm(matrix[:3, 1]), atol=1e-5)


def test_bonsai_opens_3_0_viewpoints_or_fails_only_on_their_colouring(bonsai):
    # Bonsai 0.8.1 reads a 3.0 colouring with 2.1's layout (Color/Component instead of
    # Color/Components/Component): recorded here, so a Bonsai that fixes it shows up.
    for topic in bonsai["3.0"]["topics"]:
        error = topic.get("viewpoint_error")
        if error is not None:
            assert "component" in error
        else:
            matrix = np.array(bonsai["expected"]["matrix"])
            world = np.array(topic["camera"]["matrix_world"])
            assert np.allclose(world[:3, 3], matrix[:3, 3], atol=1e-5)
