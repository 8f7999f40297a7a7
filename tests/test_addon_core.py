"""The add-on's core without Blender: its steps with plain fake Plan and Scene tools (classes
that record what they are asked), on the real sample model and capture. Nothing here imports
``bpy``; these tests run where Blender is not installed."""

from __future__ import annotations

import doctest
import json
import subprocess
import sys
import types

import numpy as np
import pytest
from conftest import REPO, SAMPLE_MODELS

from blender_addon import core
from fv_bim.dread import points_csv, points_json
from fv_bim.model import model_of_file, open_model
from fv_bim.results import STATES
from fv_bim.targets import targets_csv, targets_json
from fv_vision.errors import FvError

CAPTURES = SAMPLE_MODELS / "captures"
SQUARE = "2wm$rOUkDVYxf97ugwTJKF"
#: A far scene origin, as Bonsai's false origin or the add-on's own would give.
OFFSET = np.array([-12.0, -5.0, -3.0])


class FakePlan:
    """A plan whose objects are strings: "object <GlobalId>" for a product with a body, "empty
    <GlobalId>" for one without (as Bonsai shows assemblies); records its calls."""

    def __init__(self, model, *, transform=None, live=False):
        self.model, self.live, self.calls = model, live, []
        self.transform = np.eye(4) if transform is None else transform

    def get_path(self):
        return str(self.model.path)

    def get_label(self):
        return self.model.path.name

    def get_model(self):
        self.calls.append("get_model")
        return self.model

    def get_transform(self, model):
        return self.transform

    def show(self, model, transform):
        self.calls.append(("show", transform))
        return self.get_objects(model)

    def get_objects(self, model):
        return {
            p.GlobalId: f"{'object' if p.Representation else 'empty'} {p.GlobalId}"
            for p in model.file.by_type("IfcProduct")
        }

    def get_element(self, obj):
        return obj.split(" ", 1)[1] if obj else None

    def edit(self, name, action):
        self.calls.append(("edit", name))
        return action()


class FakeScene:
    """A scene that keeps its transform and records every object it is asked to make."""

    def __init__(self, transform=None):
        self.transform = np.eye(4) if transform is None else transform
        self.calls = []

    def get_transform(self):
        return self.transform

    def set_transform(self, transform):
        self.transform = transform

    def color_objects(self, objects, states, *, materials):
        self.calls.append(("color_objects", objects, states, materials))

    def show_colors(self):
        self.calls.append(("show_colors",))

    def isolate(self, objects):
        self.calls.append(("isolate", list(objects)))

    def has_surface(self, obj):
        return obj is not None and obj.startswith("object")

    def restore(self):
        self.calls.append(("restore",))

    def clear(self, layer):
        self.calls.append(("clear", layer))

    def show_outline(self, name, loops, *, state=None):
        self.calls.append(("show_outline", name, loops, state))
        return name

    def show_labels(self, name, points, texts):
        self.calls.append(("show_labels", name, points, list(texts)))
        return [f"{name} {text}" for text in texts]

    def show_points(self, name, points, *, kind):
        self.calls.append(("show_points", name, points, kind))
        return name

    def show_camera(self, matrix, lens):
        self.calls.append(("show_camera", matrix, lens))
        return "FV camera"

    def made(self, call: str) -> list:
        return [c for c in self.calls if c[0] == call]


def _moved(points):
    return np.asarray(points) + OFFSET


@pytest.fixture(scope="module")
def square_model():
    return open_model(SAMPLE_MODELS / "square_extrusion.ifc")


@pytest.fixture(scope="module")
def registered(square_model):
    """The square sample: model opened, capture loaded and registered (no check yet)."""
    session = core.Session()
    session.use_model(square_model)
    session.load_capture(CAPTURES / "square_ok.npz")
    session.register(None, CAPTURES / "square_ok.obs.csv")
    return session


@pytest.fixture
def offset():
    transform = np.eye(4)
    transform[:3, 3] = OFFSET
    return transform


def test_core_examples_run():
    assert doctest.testmod(core, optionflags=doctest.ELLIPSIS).failed == 0


def test_core_and_its_examples_need_no_bpy():
    script = (
        "import sys, doctest\n"
        "sys.modules['bpy'] = None  # import bpy now fails, as where Blender is not installed\n"
        "from blender_addon import core\n"
        "result = doctest.testmod(core)\n"
        "print(result.attempted, result.failed)\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", script], cwd=REPO, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr[-2000:]
    attempted, failed = map(int, done.stdout.split())
    assert attempted > 10 and failed == 0


def test_one_color_for_each_of_the_librarys_states():
    assert tuple(core.STATE_COLORS) == STATES
    assert all(
        len(rgba) == 4 and 0 <= min(rgba) <= max(rgba) <= 1 for rgba in core.STATE_COLORS.values()
    )


def test_open_plan_starts_over_on_the_plans_model_and_places_it(square_model, offset):
    session = core.Session(registration="stale", run="stale", traced=["stale"])
    plan, scene = FakePlan(square_model, transform=offset), FakeScene()
    shown = core.open_plan(session, plan, scene)
    assert session.model is square_model and session.registration is session.run is None
    assert session.traced == [] and plan.calls[0] == "get_model"
    assert scene.transform is offset and plan.calls[1][1] is offset  # shown through it
    assert shown == plan.get_objects(square_model)


def test_check_colours_the_plan_and_shows_the_run_in_the_scene_frame(registered, offset):
    plan, scene = FakePlan(registered.model), FakeScene(offset)
    run = core.check_elements(registered, plan, scene, [SQUARE], tolerance=0.02)
    assert run is registered.run
    [(_, objects, states, materials)] = scene.made("color_objects")
    assert objects == plan.get_objects(registered.model) and materials  # the add-on's own objects
    assert states == core.element_states(registered.model, run)
    assert states[SQUARE] == "within"
    assert ("isolate", []) in scene.calls and not scene.made("show_colors")  # own materials show
    first = scene.calls.index(("clear", "as-built"))  # the previous check's objects go first
    assert first < min(scene.calls.index(c) for c in scene.made("show_outline"))
    [(_, name, loops, state), (_, marker, planned, marker_state)] = scene.made("show_outline")
    assert (name, state) == ("FV as-built square frame", None)
    for shown, measured in zip(loops, run.elements[0].measured_loops, strict=True):
        assert np.allclose(shown, _moved(measured), atol=1e-9)
    # The frame has no object of its own: its planned outline in its state's colour marks it.
    assert (marker, marker_state) == ("FV planned square frame", "within")
    for shown, loop in zip(planned, run.elements[0].planned_loops, strict=True):
        assert np.allclose(shown, _moved(loop), atol=1e-9)
    [(_, name, points, kind)] = scene.made("show_points")
    assert (name, kind) == ("FV plane square frame", "plane") and 100 < len(points) <= 5000
    [(_, matrix, lens)] = scene.made("show_camera")
    assert np.allclose(matrix, offset @ core.camera_pose(run.registration))
    assert lens == core.camera_lens(registered.capture.intrinsics)


def test_bonsais_checked_objects_only_are_coloured_and_the_views_show_it(registered):
    plan, scene = FakePlan(registered.model, live=True), FakeScene()
    core.check_elements(registered, plan, scene, [SQUARE], tolerance=0.02)
    [(_, objects, states, materials)] = scene.made("color_objects")
    assert not materials  # Bonsai's materials are the IFC's styles
    members = {m.GlobalId for m in registered.model.file.by_type("IfcMember")}
    assert set(objects) == members | {SQUARE}  # stakes, site, storey: left as they were
    assert scene.made("show_colors") == [("show_colors",)]  # Bonsai's views colour by material


def test_isolate_hides_the_plans_unchecked_objects(registered):
    plan, scene = FakePlan(registered.model, live=True), FakeScene()
    core.check_elements(registered, plan, scene, [SQUARE], tolerance=0.02, isolate=True)
    [(_, hidden)] = scene.made("isolate")
    stakes = {f"object {a.GlobalId}" for a in registered.model.file.by_type("IfcAnnotation")}
    assert stakes <= set(hidden) and f"empty {SQUARE}" not in hidden
    assert not {f"object {m.GlobalId}" for m in registered.model.file.by_type("IfcMember")} & set(
        hidden
    )
    core.clear_scene(scene)
    assert scene.calls[-1] == ("restore",)


def test_registration_shows_the_cloud_and_the_stakes_with_their_residuals(registered, offset):
    from fv_bim.georef import stakes_from_model

    scene = FakeScene(offset)
    shown = core.show_registration(registered, scene)
    assert scene.calls[0] == ("clear", "capture")  # the previous registration's objects go
    [cloud, surveyed, observed] = scene.made("show_points")
    assert shown["cloud"] == cloud[1] == "FV capture cloud" and cloud[3] == "cloud"
    assert 10_000 < len(cloud[2]) <= core.CLOUD_POINTS
    # The cloud is the capture in project coordinates: the frame's face is in it, where planned.
    face = registered.check([SQUARE], tolerance=0.02).elements[0].planned_loops[0]
    normal = np.cross(face[1] - face[0], face[2] - face[0])
    points = cloud[2] - OFFSET
    # Less the stakes' tag plates, which stand about in the face's plane beside the frame.
    plates = np.array(list(stakes_from_model(registered.model).values()))
    points = points[np.linalg.norm(points[:, None] - plates[None], axis=2).min(axis=1) > 0.2]
    on_face = points[np.abs((points - face[0]) @ (normal / np.linalg.norm(normal))) < 0.005]
    assert len(on_face) > 500
    low, high = face.min(axis=0) - 0.05, face.max(axis=0) + 0.05
    assert np.mean(np.all((on_face >= low) & (on_face <= high), axis=1)) > 0.9
    # Surveyed stakes where the model has them, observed ones their residual away.
    residuals = registered.registration.residuals
    names = list(residuals)
    model_stakes = stakes_from_model(registered.model)
    assert np.allclose(surveyed[2] - OFFSET, [model_stakes[n] for n in names], atol=1e-9)
    distances = np.linalg.norm(surveyed[2] - observed[2], axis=1)
    assert np.allclose(distances, [residuals[n] for n in names], atol=1e-9)
    [(_, _, at, texts)] = scene.made("show_labels")
    assert texts == [f"{n} {1000 * residuals[n]:.1f} mm" for n in names]
    assert np.allclose(at, surveyed[2])


def test_parts_take_their_assemblys_state_and_the_rest_is_unchecked(square_model):
    deviation = types.SimpleNamespace(state="near", verdict="FAIL")
    checked = types.SimpleNamespace(global_id=SQUARE, deviation=deviation)
    states = core.element_states(square_model, types.SimpleNamespace(all_checks=[checked]))
    members = [m.GlobalId for m in square_model.file.by_type("IfcMember")]
    assert {states[m] for m in members} == {"near"} and states[SQUARE] == "near"
    assert states[square_model.file.by_type("IfcSite")[0].GlobalId] == "unchecked"


def test_an_assembly_stands_for_its_parts(square_model):
    members = [m.GlobalId for m in square_model.file.by_type("IfcMember")]
    assert sorted(core.with_parts(square_model, [SQUARE])) == sorted(members)
    assert core.with_parts(square_model, [members[0], SQUARE]) == [members[0], *members[1:]]


def test_dread_points_shown_listed_and_exported_as_fv_points(square_model, offset, tmp_path):
    session, scene = core.Session(model=square_model), FakeScene(offset)
    rows = core.show_dread_points(session, scene, [SQUARE])
    traced = session.traced
    assert len(traced) == 4 and len(rows) == sum(len(e.points) for e in traced)
    assert rows[0].trace.startswith("#") and rows[0].member
    [(_, name, points, kind)] = scene.made("show_points")
    assert (name, kind) == ("FV D-READ points", "dread")
    assert np.allclose(points, _moved(np.vstack([e.points for e in traced])))
    core.export_points(session, tmp_path / "p.csv")
    assert (tmp_path / "p.csv").read_text() == points_csv(traced)
    core.export_points(session, tmp_path / "p.json")
    expected = points_json(square_model, traced, [])
    written = json.loads((tmp_path / "p.json").read_text())
    assert [e["points"] for e in written["elements"]] == [
        e["points"].tolist() for e in expected["elements"]
    ]
    assert written["skipped"] == [] and written["unit_scale"] == expected["unit_scale"]


def test_targets_shown_listed_and_exported_as_fv_targets(square_model, tmp_path):
    session, scene = core.Session(model=square_model), FakeScene()
    rows = core.show_targets(session, scene, [SQUARE], spacing=0.15)
    [targets] = session.targets
    assert len(rows) == len(targets.points) > 0
    assert scene.made("show_points")[0][3] == "target"
    core.export_targets(session, tmp_path / "t.csv")
    assert (tmp_path / "t.csv").read_text() == targets_csv(session.targets)
    core.export_targets(session, tmp_path / "t.json")
    expected = targets_json(targets, file=str(square_model.path))
    assert json.loads((tmp_path / "t.json").read_text()) == json.loads(json.dumps(expected))


def test_each_step_says_which_step_comes_first(square_model, tmp_path):
    with pytest.raises(FvError, match="open the model first"):
        core.Session().check([SQUARE], tolerance=0.02)
    with pytest.raises(FvError, match="show D-READ points first"):
        core.export_points(core.Session(model=square_model), tmp_path / "p.csv")
    with pytest.raises(FvError, match="show target points first"):
        core.export_targets(core.Session(model=square_model), tmp_path / "t.csv")
    with pytest.raises(FvError, match="run Check first"):
        core.show_check(core.Session(model=square_model), FakePlan(square_model), FakeScene())
    assert not list(tmp_path.iterdir())


def test_register_is_the_librarys_register_capture(registered, monkeypatch):
    import dataclasses

    import fv_bim.register

    session = dataclasses.replace(registered)  # the shared session keeps its registration
    calls = []
    monkeypatch.setattr(
        fv_bim.register, "register_capture", lambda *a, **kw: calls.append((a, kw)) or "pose"
    )
    assert session.register("s.csv", "o.csv", crs="map", similarity=True) == "pose"
    [(args, kwargs)] = calls
    assert args == (registered.model, registered.capture)
    assert kwargs["depth"] is registered.depth
    assert {k: kwargs[k] for k in ("obs_path", "stakes_path", "stakes_crs", "similarity")} == {
        "obs_path": "o.csv",
        "stakes_path": "s.csv",
        "stakes_crs": "map",
        "similarity": True,
    }


def test_chosen_elements_typed_then_selected_then_active(square_model):
    plan = FakePlan(square_model)
    assert core.chosen_elements(plan, "a, b", ["object c"], "object d") == ["a", "b"]
    assert core.chosen_elements(plan, "", ["object c", "object c", None], "object d") == ["c"]
    assert core.chosen_elements(plan, "", [None], "object d") == ["d"]
    assert core.chosen_elements(plan, "", [], None) == []


def test_an_aggregation_cycle_is_refused_not_walked_for_ever(tmp_path):
    import ifcopenshell
    import ifcopenshell.api

    from fv_bim.model import open_model
    from fv_vision.errors import ModelError

    f = ifcopenshell.file(schema="IFC4")
    ifcopenshell.api.run("root.create_entity", f, ifc_class="IfcProject", name="P")
    ifcopenshell.api.run("unit.assign_unit", f)
    a = ifcopenshell.api.run("root.create_entity", f, ifc_class="IfcElementAssembly", name="A")
    b = ifcopenshell.api.run("root.create_entity", f, ifc_class="IfcElementAssembly", name="B")
    f.createIfcRelAggregates(ifcopenshell.guid.new(), None, None, None, a, [b])
    f.createIfcRelAggregates(ifcopenshell.guid.new(), None, None, None, b, [a])
    path = tmp_path / "cycle.ifc"
    f.write(str(path))
    model = open_model(path)
    with pytest.raises(ModelError, match="leads back to itself"):
        core.element_states(model, types.SimpleNamespace(all_checks=()))


@pytest.fixture
def own_check(registered):
    """The square frame checked on a model of its own (tests change it), with the shared
    capture and registration."""
    session = core.Session(capture=registered.capture, depth=registered.depth)
    session.model = open_model(SAMPLE_MODELS / "square_extrusion.ifc")
    session.registration = registered.registration
    session.check([SQUARE], tolerance=0.02)
    return session


def test_a_live_plan_is_looked_up_again_at_every_step(own_check, square_model):
    live = FakePlan(square_model, live=True)
    run = own_check.run
    core.follow_plan(own_check, live)
    assert own_check.model is square_model and own_check.run is run  # results stay
    own = FakePlan(open_model(SAMPLE_MODELS / "square_extrusion.ifc"))
    core.follow_plan(own_check, own)
    assert own_check.model is square_model and own.calls == []  # the add-on's own file stays


def test_write_is_one_edit_of_the_plan_found_by_globalid(own_check, square_model):
    plan = FakePlan(square_model, live=True)
    core.follow_plan(own_check, plan)  # Bonsai reloaded: the same project, another file object
    psets = core.write_deviation(own_check, plan)
    assert ("edit", "fv.write_deviation") in plan.calls and len(psets) == 5
    from fv_bim.writeback import read_deviation

    # The pset holds figures rounded to 0.1 mm (0.0001 in this metre model).
    assert read_deviation(square_model, SQUARE)["HausdorffDistance"] == pytest.approx(
        own_check.run.elements[0].deviation.hausdorff, abs=5e-5
    )


def test_write_is_refused_when_the_plan_changed_since_the_check(own_check):
    model = own_check.model
    stud = next(m for m in model.file.by_type("IfcMember") if m.Name == "stud 1")
    point = stud.ObjectPlacement.RelativePlacement.Location
    x, y, z = point.Coordinates
    point.Coordinates = (x + 0.05 / model.unit_scale, y, z)
    plan = FakePlan(open_model(SAMPLE_MODELS / "square_extrusion.ifc"), live=True)
    plan.model = model_of_file(model.file, model.path)  # placements read again, not cached
    core.follow_plan(own_check, plan)
    with pytest.raises(FvError, match=r"plan changed since the check \(stud 1: .*run Check again"):
        core.write_deviation(own_check, plan)
    from fv_bim.writeback import read_deviation

    assert read_deviation(model, SQUARE) is None  # nothing written
    model.file.remove(stud)
    with pytest.raises(
        FvError, match=r"\(stud 1, 3hYVfvu9bMtRgUEn0Jdi0D:|\(3hYVfvu9bMtRgUEn0Jdi0D"
    ):
        core.write_deviation(own_check, plan)


def test_save_refuses_the_open_project_and_the_inputs(own_check, tmp_path):
    from fv_vision.errors import OutputError

    project = str(own_check.model.path)
    with pytest.raises(OutputError, match="Bonsai's open project"):
        core.save_ifc(own_check, FakePlan(own_check.model, live=True), project)
    with pytest.raises(OutputError, match="overwrite an input"):
        core.save_ifc(own_check, FakePlan(own_check.model), project)
    obs = tmp_path / "obs.ifc"
    obs.write_text("not mine")
    with pytest.raises(OutputError, match="overwrite an input"):
        core.save_ifc(own_check, FakePlan(own_check.model), obs, inputs=(str(obs),))
    out = core.save_ifc(own_check, FakePlan(own_check.model, live=True), tmp_path / "new.ifc")
    assert open_model(out).by_guid(SQUARE).Name == "square frame"


def test_the_scene_origin_turns_with_bonsais_false_origin():
    x_axis = (0.995788774458495, 0.09167724179123496)  # IOSfiles_large_offset.ifc in Bonsai
    origin = np.array([114502.766318516, 1185944.009, 0.0])
    transform = core.origin_transform(origin, x_axis)
    assert np.allclose(core.to_scene(transform, origin), 0.0, atol=1e-9)
    assert np.allclose(transform[:3, :3] @ transform[:3, :3].T, np.eye(3), atol=1e-15)
    along = core.to_scene(transform, origin + [*x_axis, 0.0])
    assert np.allclose(along, [np.hypot(*x_axis), 0.0, 0.0], atol=1e-9)
    assert "turned 5.2601° about the vertical" in core.describe_origin(transform)
