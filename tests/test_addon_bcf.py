"""The add-on's Export BCF button (bpy module, headless): the topics of the panel's last check,
as ``fv check --bcf`` writes them, never over an input."""

from __future__ import annotations

import bcf.bcfxml
import numpy as np
import pytest
from conftest import SAMPLE_MODELS

bpy = pytest.importorskip("bpy", reason="the bpy module (pip install bpy==5.0.*) is not installed")

import blender_addon  # noqa: E402
from blender_addon import tool  # noqa: E402

CAPTURES = SAMPLE_MODELS / "captures"
RECTANGLE = "0phgXNje1PWPPAgyrtMffC"


@pytest.fixture(scope="module")
def checked():
    """The rectangle frame (its centre stud 25 mm off) checked from the panel against 10 mm."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    blender_addon.register()
    scene = bpy.context.scene
    props = scene.framevision
    props.model_path = str(SAMPLE_MODELS / "rectangle_extrusion.ifc")
    props.capture_path = str(CAPTURES / "rectangle_stud_25mm.npz")
    props.obs_path = str(CAPTURES / "rectangle_stud_25mm.obs.csv")
    for step in ("open_model", "load_capture", "register"):
        assert getattr(bpy.ops.fv, step)() == {"FINISHED"}
    with pytest.raises(RuntimeError, match="Run Check first"):
        bpy.ops.fv.export_bcf(filepath="/tmp/never-written.bcf")
    props.element_guid = RECTANGLE
    props.tolerance = 0.01
    assert bpy.ops.fv.check() == {"FINISHED"}
    yield scene
    blender_addon.unregister()


@pytest.mark.parametrize("version", ["2.1", "3.0"])
def test_export_bcf_writes_a_topic_per_element_out_of_tolerance(checked, tmp_path, version):
    run = tool.session(checked).run
    out = tmp_path / "issues.bcf"
    assert bpy.ops.fv.export_bcf(filepath=str(out), version=version) == {"FINISHED"}
    wanted = {
        c.global_id for c in run.all_checks if c.deviation.verdict in ("FAIL", "INCONCLUSIVE")
    }
    assert wanted
    with bcf.bcfxml.load(out) as xml:
        assert xml.version.version_id == version
        selected = set()
        for topic in xml.topics.values():
            (viewpoint,) = topic.viewpoints.values()
            selected |= set(viewpoint.get_selected_guids())
            camera = viewpoint.visualization_info.perspective_camera
            position = [
                camera.camera_view_point.x,
                camera.camera_view_point.y,
                camera.camera_view_point.z,
            ]
            assert np.allclose(position, run.registration.matrix[:3, 3], atol=1e-9)
            assert viewpoint.snapshot.startswith(b"\x89PNG")
    assert selected == wanted


def test_export_bcf_refuses_an_input_and_leaves_it_untouched(checked):
    model = checked.framevision.model_path
    before = open(model, "rb").read()
    with pytest.raises(RuntimeError, match="overwrite an input"):
        bpy.ops.fv.export_bcf(filepath=model)
    assert open(model, "rb").read() == before
