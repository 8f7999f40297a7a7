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
from fv_bim.model import open_model
from fv_bim.results import STATES
from fv_bim.targets import targets_csv, targets_json
from fv_vision.errors import FvError

CAPTURES = SAMPLE_MODELS / "captures"
SQUARE = "2wm$rOUkDVYxf97ugwTJKF"
#: A far scene origin, as Bonsai's false origin or the add-on's own would give.
OFFSET = np.array([-12.0, -5.0, -3.0])


class FakePlan:
    """A plan whose objects are strings "object <GlobalId>"; records its calls."""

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
        return {p.GlobalId: f"object {p.GlobalId}" for p in model.file.by_type("IfcMember")}

    def get_element(self, obj):
        return obj.removeprefix("object ") if obj else None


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

    def clear(self, layer):
        self.calls.append(("clear", layer))

    def show_outline(self, name, loops):
        self.calls.append(("show_outline", name, loops))
        return name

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
    assert scene.calls[1] == ("clear", "as-built")  # the previous check's objects go first
    [(_, name, loops)] = scene.made("show_outline")
    assert name == "FV as-built square frame"
    for shown, measured in zip(loops, run.elements[0].measured_loops, strict=True):
        assert np.allclose(shown, _moved(measured), atol=1e-9)
    [(_, name, points, kind)] = scene.made("show_points")
    assert (name, kind) == ("FV plane square frame", "plane") and 100 < len(points) <= 5000
    [(_, matrix, lens)] = scene.made("show_camera")
    assert np.allclose(matrix, offset @ core.camera_pose(run.registration))
    assert lens == core.camera_lens(registered.capture.intrinsics)


def test_bonsais_objects_keep_their_materials(registered):
    plan, scene = FakePlan(registered.model, live=True), FakeScene()
    core.check_elements(registered, plan, scene, [SQUARE], tolerance=0.02)
    [(_, _, _, materials)] = scene.made("color_objects")
    assert not materials  # Bonsai's materials are the IFC's styles


def test_parts_take_their_assemblys_state_and_the_rest_is_unchecked(square_model):
    checked = types.SimpleNamespace(global_id=SQUARE, deviation=types.SimpleNamespace(state="near"))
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
    assert json.loads((tmp_path / "p.json").read_text()) == json.loads(json.dumps(expected))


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
    import fv_bim.register

    calls = []
    monkeypatch.setattr(
        fv_bim.register, "register_capture", lambda *a, **kw: calls.append((a, kw)) or "pose"
    )
    assert registered.register("s.csv", "o.csv", crs="map", similarity=True) == "pose"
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
