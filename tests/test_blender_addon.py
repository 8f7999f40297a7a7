"""The Blender add-on with the bpy module (headless): panel flow, colours, IFC, .blend, render,
the built zip, Bonsai's path (against tests/bonsai_standin.py, on bpy 5.0; real Bonsai in
tests/test_bonsai_real.py) and a far-away model."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import REPO, SAMPLE_MODELS, shared_data

bpy = pytest.importorskip("bpy", reason="the bpy module (pip install bpy==5.0.*) is not installed")

import blender_addon  # noqa: E402
from blender_addon import core, operators, tool, ui  # noqa: E402
from fv_bim.dread import points_csv, trace_element  # noqa: E402
from fv_bim.model import open_model, placement_matrix  # noqa: E402
from fv_bim.results import STATE_LABELS, STATES, deviation_state  # noqa: E402
from fv_bim.targets import targets_csv, targets_json  # noqa: E402
from fv_bim.writeback import read_deviation  # noqa: E402

CAPTURES = SAMPLE_MODELS / "captures"
SQUARE = "2wm$rOUkDVYxf97ugwTJKF"
RECTANGLE = "0phgXNje1PWPPAgyrtMffC"


@pytest.fixture(scope="module")
def addon():
    """The add-on registered once for the module (bpy import and registration take seconds)."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    blender_addon.register()
    yield blender_addon
    blender_addon.unregister()


@pytest.fixture
def scene(addon):
    """An empty file with the add-on's properties (sessions are forgotten on load)."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return bpy.context.scene


def _load_sample(scene, model: str, capture: str, *, stakes: str | None = None):
    props = scene.framevision
    props.model_path = str(SAMPLE_MODELS / model)
    props.capture_path = str(CAPTURES / f"{capture}.npz")
    props.obs_path = str(CAPTURES / f"{capture}.obs.csv")
    props.stakes_path = str(SAMPLE_MODELS / stakes) if stakes else ""
    assert bpy.ops.fv.open_model() == {"FINISHED"}
    assert bpy.ops.fv.load_capture() == {"FINISHED"}
    assert bpy.ops.fv.register() == {"FINISHED"}
    return props


@pytest.fixture
def square(scene):
    """The square sample frame opened, loaded, registered and checked from the panel."""
    props = _load_sample(scene, "square_extrusion.ifc", "square_ok")
    props.element_guid = SQUARE
    assert bpy.ops.fv.check() == {"FINISHED"}
    return scene


def test_register_and_unregister_twice_in_a_row(addon):
    for _ in range(2):
        blender_addon.unregister()
        assert not hasattr(bpy.types.Scene, "framevision")
        assert not hasattr(bpy.types, "FV_PT_framevision")
        blender_addon.register()
    assert hasattr(bpy.types.Scene, "framevision") and hasattr(bpy.ops.fv, "check")


def test_polls_say_why_an_operator_is_unavailable(scene):
    assert not bpy.ops.fv.check.poll()
    with pytest.raises(RuntimeError, match="Open the model first"):
        bpy.ops.fv.check()
    with pytest.raises(RuntimeError, match="Run Check first"):
        bpy.ops.fv.write_deviation()
    with pytest.raises(RuntimeError, match="Set the capture path first"):
        bpy.ops.fv.load_capture()


def test_a_failure_is_one_sentence_in_the_report(scene):
    props = scene.framevision
    props.model_path = str(SAMPLE_MODELS / "missing.ifc")
    with pytest.raises(RuntimeError) as error:
        bpy.ops.fv.open_model()
    message = str(error.value)
    assert "missing.ifc" in message and "Traceback" not in message
    assert message.strip().count("\n") == 0


def test_panel_check_fills_the_results_and_registration(square):
    props = square.framevision
    assert props.capture_frames == 30 and (props.capture_width, props.capture_height) == (848, 480)
    assert props.registered and 0 < props.registration_rms < 0.005
    assert {r.name for r in props.residuals} >= {"S1", "S2", "S3"}
    run = tool.session(square).run
    assert [r.global_id for r in props.results] == [c.global_id for c in run.all_checks]
    first = props.results[0]
    assert first.ifc_class == "IfcElementAssembly" and first.within and first.state == "within"
    assert first.hausdorff == pytest.approx(run.elements[0].deviation.hausdorff, abs=1e-9)


def test_plan_objects_are_coloured_by_their_own_deviation(scene):
    props = _load_sample(scene, "rectangle_extrusion.ifc", "rectangle_stud_25mm")
    props.element_guid = RECTANGLE
    props.tolerance = 0.012  # stud 2 is ~26 mm off: beyond twice this
    assert bpy.ops.fv.check() == {"FINISHED"}
    run = tool.session(scene).run
    objects = tool.plan_objects()
    states = {c.global_id: core.color_state(c.deviation) for c in run.elements[0].members}
    stud = max(run.elements[0].members, key=lambda c: c.deviation.hausdorff)
    assert deviation_state(stud.deviation.hausdorff, 0.012) == "beyond"
    assert states[stud.global_id] == "beyond" and len(set(states.values())) > 1
    for global_id, state in states.items():
        assert tuple(objects[global_id].color) == pytest.approx(core.STATE_COLORS[state], abs=1e-6)
        assert objects[global_id].data.materials[0].name == f"FV {state}"
    tool.color_objects(objects, {}, materials=True)  # nothing checked: all grey
    assert all(
        tuple(o.color) == pytest.approx(core.STATE_COLORS["unchecked"]) for o in objects.values()
    )


def test_near_between_one_and_two_tolerances(scene):
    props = _load_sample(scene, "rectangle_extrusion.ifc", "rectangle_stud_25mm")
    props.element_guid = RECTANGLE
    assert bpy.ops.fv.check() == {"FINISHED"}  # 20 mm: stud 2 (~27 mm) near
    stud = max(tool.session(scene).run.elements[0].members, key=lambda c: c.deviation.hausdorff)
    assert tuple(tool.plan_objects()[stud.global_id].color) == pytest.approx(
        core.STATE_COLORS["near"]
    )
    assert [r.state for r in props.results if r.global_id == stud.global_id] == ["near"]


def test_outline_plane_and_camera_are_in_project_coordinates(square):
    sess = tool.session(square)
    check = sess.run.elements[0]
    outline = bpy.data.objects["FV as-built square frame"]
    loops = [np.array([p.co[:3] for p in spline.points]) for spline in outline.data.splines]
    for shown, measured in zip(loops, check.measured_loops, strict=True):
        assert np.abs(shown - measured).max() < 1e-5
    plane = bpy.data.objects["FV plane square frame"]
    z = np.array([v.co for v in plane.data.vertices])
    assert len(z) > 100
    normal = np.cross(*(check.planned_loops[0][1:3] - check.planned_loops[0][0]))
    normal /= np.linalg.norm(normal)
    assert np.abs((z - check.planned_loops[0][0]) @ normal).max() < 0.01  # on the planned face
    camera = bpy.data.objects["FV camera"]
    lens = np.array(sess.registration.to_project(np.zeros(3)))
    assert np.abs(np.array(camera.matrix_world.translation) - lens).max() < 1e-5
    centre = np.vstack(check.planned_loops).mean(axis=0)
    look = np.array(camera.matrix_world.to_3x3() @ bpy_vector((0, 0, -1)))
    to_frame = (centre - lens) / np.linalg.norm(centre - lens)
    assert look @ to_frame > 0.9  # looking at the frame


def bpy_vector(values):
    from mathutils import Vector

    return Vector(values)


def test_write_deviation_then_save_ifc(square, tmp_path):
    assert bpy.ops.fv.write_deviation() == {"FINISHED"}
    assert square.framevision.annotated
    out = tmp_path / "checked.ifc"
    assert bpy.ops.fv.save_ifc(filepath=str(out)) == {"FINISHED"}
    run = tool.session(square).run
    back = read_deviation(open_model(out), SQUARE)
    # The pset holds figures rounded to 0.1 mm (0.0001 in this metre model).
    assert back["HausdorffDistance"] == pytest.approx(run.elements[0].deviation.hausdorff, abs=5e-5)
    assert back["WithinTolerance"] is True
    with pytest.raises(RuntimeError, match="overwrite an input"):
        bpy.ops.fv.save_ifc(filepath=square.framevision.model_path)


def test_points_and_targets_shown_and_exported(square, tmp_path):
    props = square.framevision
    sess = tool.session(square)
    assert bpy.ops.fv.show_points() == {"FINISHED"}  # the assembly stands for its 4 members
    traced = sess.traced
    assert len(traced) == 4
    shown = bpy.data.objects["FV D-READ points"]
    assert len(shown.data.vertices) == sum(len(e.points) for e in traced)
    rows = [p for p in props.points if p.kind == "DREAD"]
    assert rows[0].trace.startswith("#") and rows[0].member
    assert bpy.ops.fv.export_points(filepath=str(tmp_path / "p.csv")) == {"FINISHED"}
    assert (tmp_path / "p.csv").read_text() == points_csv(traced)
    assert bpy.ops.fv.show_targets() == {"FINISHED"}
    assert bpy.ops.fv.export_targets(filepath=str(tmp_path / "t.json")) == {"FINISHED"}
    expected = targets_json(sess.targets[0], file=str(sess.model.path))
    assert json.loads((tmp_path / "t.json").read_text()) == json.loads(json.dumps(expected))
    assert len(bpy.data.objects["FV targets"].data.vertices) == len(expected["points"])
    assert bpy.ops.fv.export_targets(filepath=str(tmp_path / "t.csv")) == {"FINISHED"}
    assert (tmp_path / "t.csv").read_text() == targets_csv(sess.targets)


class _Layout:
    """A stand-in UILayout: records labels, props and operators; every sub-layout is one too."""

    def __init__(self, log):
        self.log = log

    def __getattr__(self, name):
        def call(*args, **kwargs):
            self.log.append((name, args, kwargs))
            return _Layout(self.log)

        return call


def test_panel_draw_lays_out_from_cached_properties_only(square, monkeypatch):
    log = []
    monkeypatch.setattr(tool, "session", lambda scene: pytest.fail("draw() touched the session"))
    ui.FV_PT_framevision.draw(type("Panel", (), {"layout": _Layout(log)})(), bpy.context)
    operators_drawn = {args[0] for name, args, _ in log if name == "operator"}
    assert operators_drawn == {cls.bl_idname for cls in operators.classes}
    labels = " | ".join(kw.get("text", "") for name, _, kw in log if name == "label")
    assert "RMS" in labels and "30 frames, 848x480" in labels
    for state in STATES:
        assert STATE_LABELS[state] in labels
    lists = [args[0] for name, args, _ in log if name == "template_list"]
    assert lists == ["FV_UL_residuals", "FV_UL_results"]


def test_blend_saved_and_reopened(square, tmp_path):
    path = tmp_path / "checked.blend"
    tool.save_blend(path)
    assert path.is_file() and not list(tmp_path.glob("*.blend1"))
    bpy.ops.wm.open_mainfile(filepath=str(path))
    scene = bpy.context.scene
    assert len(scene.framevision.results) == 5 and scene.framevision.results[0].within
    assert tuple(bpy.data.objects["IfcMember/stud 1"].color) == pytest.approx(
        core.STATE_COLORS["within"]
    )
    assert "FV camera" in bpy.data.objects and "FV as-built square frame" in bpy.data.objects
    assert tool.session(scene).model is None  # the model is opened again, not kept stale
    assert not bpy.ops.fv.check.poll()


def test_the_session_stays_with_its_scene_when_renamed(square):
    sess = tool.session(square)
    assert sess.run is not None
    square.name = "renamed"
    assert tool.session(bpy.context.scene) is sess and bpy.ops.fv.write_deviation() == {"FINISHED"}


def test_render_from_the_registered_camera_shows_the_coloured_frame(square, tmp_path):
    import cv2

    out = tmp_path / "view.png"
    tool.render(square, bpy.data.objects["FV camera"], out, width=240)
    image = cv2.imread(str(out))[:, :, ::-1]
    assert image.shape == (136, 240, 3)
    green = (image[..., 1] > image[..., 0] + 40) & (image[..., 1] > image[..., 2] + 40)
    assert 0.02 < green.mean() < 0.5  # the frame is there, not the whole image
    ys, xs = np.nonzero(green)
    assert abs(xs.mean() / 240 - 0.5) < 0.25 and abs(ys.mean() / 136 - 0.5) < 0.25


def test_bonsai_project_is_used_coloured_and_annotated(scene, monkeypatch):
    # The Bonsai path on bpy 5.0, against the stand-in; tests/test_bonsai_real.py runs it in
    # real Bonsai 0.8.1 (bpy 4.2).
    import bonsai_standin

    model = open_model(SAMPLE_MODELS / "square_extrusion.ifc")
    false_origin, x_axis = np.array([12.0, 5.0, 3.0]), (0.6, 0.8)
    objects = bonsai_standin.place_like_bonsai(model, false_origin, x_axis)
    bonsai_standin.install(monkeypatch, model, objects, false_origin=false_origin, x_axis=x_axis)
    props = _load_sample(scene, "square_extrusion.ifc", "square_ok")
    assert props.bonsai and props.model_label == "Bonsai project"
    transform = props.transform()
    assert np.allclose(transform, core.origin_transform(false_origin, x_axis), atol=1e-12)
    assert not bpy.data.collections.get(tool.PLAN) or not bpy.data.collections[tool.PLAN].objects
    assert "FV stakes surveyed" in bpy.data.objects and "FV capture cloud" in bpy.data.objects
    member = next(g for g in objects if model.by_guid(g).is_a("IfcMember"))
    stake = next(g for g in objects if model.by_guid(g).is_a("IfcAnnotation"))
    bpy.context.view_layer.objects.active = objects[member]
    assert bpy.ops.fv.use_active() == {"FINISHED"} and props.element_guid == member
    props.element_guid = SQUARE
    assert bpy.ops.fv.check() == {"FINISHED"}
    sess = tool.session(scene)
    assert sess.model.file is model.file  # Bonsai's own file, not a copy
    assert tuple(objects[member].color) == pytest.approx(core.STATE_COLORS["within"])
    assert tuple(objects[stake].color) == pytest.approx((1, 1, 1, 1))  # not checked: as it was
    assert scene.display.shading.color_type == "OBJECT"
    outline = bpy.data.objects["FV as-built square frame"].data.splines[0]
    shown = core.to_scene(np.linalg.inv(transform), np.array([p.co[:3] for p in outline.points]))
    assert np.abs(shown - sess.run.elements[0].measured_loops[0]).max() < 1e-5
    assert tuple(bpy.data.objects["FV planned square frame"].color) == pytest.approx(
        core.STATE_COLORS["within"]
    )  # the frame, an object without a surface in Bonsai, is marked by its planned outline
    assert bpy.ops.fv.write_deviation() == {"FINISHED"}
    assert bonsai_standin.Ifc.edits == ["fv.write_deviation"]  # one of Bonsai's IFC operations
    assert read_deviation(sess.model, SQUARE)["WithinTolerance"] is True
    with pytest.raises(RuntimeError, match="is Bonsai's open project"):
        bpy.ops.fv.save_ifc(filepath=str(model.path))
    assert bpy.ops.fv.clear() == {"FINISHED"}
    assert tuple(objects[member].color) == pytest.approx((1, 1, 1, 1))
    assert scene.display.shading.color_type == "MATERIAL" and not props.saved_shading
    assert "FV as-built square frame" not in bpy.data.objects


def test_isolate_checked_hides_the_rest_until_clear(scene, monkeypatch):
    import bonsai_standin

    model = open_model(SAMPLE_MODELS / "square_extrusion.ifc")
    objects = bonsai_standin.place_like_bonsai(model, (0.0, 0.0, 0.0))
    bonsai_standin.install(monkeypatch, model, objects)
    props = _load_sample(scene, "square_extrusion.ifc", "square_ok")
    props.element_guid, props.isolate_checked = SQUARE, True
    assert bpy.ops.fv.check() == {"FINISHED"}
    checked = {SQUARE, *(m.GlobalId for m in model.file.by_type("IfcMember"))}
    hidden = {g for g, obj in objects.items() if obj.hide_get()}
    assert hidden == set(objects) - checked and len(hidden) == 8  # stakes and spatial elements
    assert bpy.ops.fv.clear() == {"FINISHED"}
    assert not any(obj.hide_get() for obj in objects.values())


def test_an_undone_check_is_not_written(square):
    sess = tool.session(square)
    square.framevision.run_token = "an earlier check"  # what an undo restores on the Scene
    tool.forget_undone(square)
    assert sess.run is None
    with pytest.raises(RuntimeError, match="Run Check first"):
        bpy.ops.fv.write_deviation()


def test_far_model_lands_where_its_elements_are(scene, monkeypatch):
    path = shared_data("ifc/IOSfiles_large_offset.ifc")
    props = scene.framevision
    props.model_path = str(path)
    assert bpy.ops.fv.open_model() == {"FINISHED"}
    origin = -props.transform()[:3, 3]
    assert np.abs(origin).max() > 1e5  # the model is ~1,000 km out: the scene has its own origin
    model = tool.session(scene).model
    for global_id, obj in list(tool.plan_objects().items())[:5]:
        planned = trace_element(model, model.by_guid(global_id)).points - origin  # float64
        shown = np.array([v.co for v in obj.data.vertices], np.float64)
        nearest = np.linalg.norm(planned[:, None] - shown[None], axis=2).min(axis=1)
        assert nearest.max() < 0.001
    # Bonsai's false origin, turned as Bonsai turns it for this file, read exactly from its
    # georeference settings: the objects' placements carried through it land where Bonsai
    # put them (tests/test_bonsai_real.py compares real Bonsai's meshes).
    import bonsai_standin

    false_origin, x_axis = np.round(origin) + [0.25, -0.5, 0.0], (0.995788774458495, 0.0916772418)
    objects = bonsai_standin.place_like_bonsai(model, false_origin, x_axis)
    bonsai_standin.install(monkeypatch, model, objects, false_origin=false_origin, x_axis=x_axis)
    transform = tool.bonsai_transform(scene, model.unit_scale)
    for global_id, obj in objects.items():
        placed = transform @ placement_matrix(model, model.by_guid(global_id))
        assert np.abs(np.array(obj.matrix_world) - placed).max() < 1e-4


@pytest.fixture(scope="module")
def built_zip(tmp_path_factory):
    """The extension zip with framevision's own wheel (the dependencies are installed here)."""
    out = tmp_path_factory.mktemp("dist")
    subprocess.run(
        [sys.executable, str(REPO / "tools" / "build_addon.py"), "--no-deps", "--out", str(out)],
        check=True,
        capture_output=True,
    )
    return next(out.glob("framevision-*.zip"))


def test_built_zip_installs_with_blenders_extension_operators(built_zip, tmp_path):
    import tomllib
    import zipfile

    with zipfile.ZipFile(built_zip) as archive:
        manifest = tomllib.loads(archive.read("blender_manifest.toml").decode())
        names = archive.namelist()
    assert manifest["id"] == "framevision" and manifest["blender_version_min"] == "4.2.0"
    assert all(w.removeprefix("./") in names for w in manifest["wheels"])
    assert any("framevision-" in w for w in manifest["wheels"])
    script = (
        "import bpy, sys\n"
        f"bpy.ops.extensions.package_install_files(filepath={str(built_zip)!r}, repo='user_default', "
        "enable_on_install=True)\n"
        "assert 'bl_ext.user_default.framevision' in sys.modules, sorted(sys.modules)\n"
        "assert hasattr(bpy.ops.fv, 'check') and hasattr(bpy.types.Scene, 'framevision')\n"
        "print('installed')\n"
    )
    env = dict(
        os.environ,
        BLENDER_USER_RESOURCES=str(tmp_path / "res"),
        XDG_CACHE_HOME=str(tmp_path / "cache"),
    )
    done = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert "installed" in done.stdout
