"""The add-on inside real Bonsai 0.8.1 on bpy 4.2.0 (Blender 4.2 LTS), as a Bonsai user runs it.

Each scenario of ``tests/bonsai_session.py`` runs in a process of its own with the Bonsai venv's
python (``tests/bonsai_env.py`` builds the venv from ``../shared/bonsai`` once per machine); the
scenarios run side by side and the tests judge what they measured. Skipped only when the kit
``../shared/bonsai`` is absent.
"""

from __future__ import annotations

import json
import math
import os
import subprocess

import bonsai_env
import numpy as np
import pytest
from conftest import REPO, shared_data

SESSION = REPO / "tests" / "bonsai_session.py"
FAR_MODEL = "ifc/IOSfiles_large_offset.ifc"
RECTANGLE = "0phgXNje1PWPPAgyrtMffC"
PSET = "FV_AsBuiltDeviation"
#: The far model's two curved elements and the radius of their arcs (metres): the project base
#: point's symbol and the survey marker's disc.
ARCS = {"19G2kjMqT2bw6US8_6I2Vy": 0.5, "19G2kjMqT2bw6US8_6I2V$": 0.035}

pytestmark = pytest.mark.skipif(
    not (bonsai_env.KIT / "setup.sh").is_file(),
    reason=f"real Bonsai's kit {bonsai_env.KIT} is not present (../shared/bonsai beside the repo)",
)


@pytest.fixture(scope="module")
def sessions(tmp_path_factory) -> dict:
    """Each scenario's results (its JSON), the scenarios run at once, one Bonsai per process."""
    python = bonsai_env.ensure_venv()
    out = tmp_path_factory.mktemp("bonsai")
    scenarios = ["project"] + (
        ["far"] if (REPO.parent / "shared" / "data" / FAR_MODEL).exists() else []
    )
    running = {}
    for name in scenarios:
        log = (out / f"{name}.log").open("w")
        command = [str(python), str(SESSION), name, str(out / f"{name}.json")]
        running[name] = subprocess.Popen(
            [*command, "--renders", str(out / "renders")],
            stdout=log,
            stderr=subprocess.STDOUT,
            cwd=out,
            # This checkout first, whichever one the venv's editable install points at now.
            env=dict(os.environ, PYTHONPATH=str(REPO)),
        )
    results = {}
    for name, process in running.items():
        status = process.wait(timeout=600)
        found = out / f"{name}.json"
        results[name] = (
            json.loads(found.read_text())
            if found.exists()
            else {"error": f"exit {status}: {(out / f'{name}.log').read_text()[-3000:]}"}
        )
    return results


def _scenario(sessions: dict, name: str) -> dict:
    found = sessions[name]
    if "error" in found:
        pytest.fail(f"the {name} session in Bonsai failed:\n{found['error']}")
    return found


@pytest.fixture(scope="module")
def project(sessions) -> dict:
    return _scenario(sessions, "project")


@pytest.fixture(scope="module")
def far(sessions) -> dict:
    shared_data(FAR_MODEL)
    return _scenario(sessions, "far")


def test_open_model_takes_bonsais_live_file(project):
    assert project["opened"] == {"live_file": True, "label": "Bonsai project", "bonsai": True}


def test_register_shows_the_cloud_and_the_stakes_with_their_residuals(project):
    registered = project["registered"]
    assert registered["names"] == ["S1", "S2", "S3", "S4", "S5"]
    assert 10_000 < registered["cloud_points"] <= 20_000
    assert registered["cloud_error"] < 1e-5 and registered["surveyed_error"] < 1e-5  # float32
    # Shown surveyed and observed stakes are their residuals apart (float32 of the scene).
    assert np.allclose(registered["shown_distances"], registered["residuals"], atol=2e-6)
    assert registered["labels"] == [
        f"{name} {1000 * r:.1f} mm"
        for name, r in zip(registered["names"], registered["residuals"], strict=True)
    ]


def test_check_colours_only_the_checked_objects_and_the_views_show_them(project):
    checked = project["checked"]
    assert {o["state"] for o in checked["colored"].values()} == {"within", "near"}
    for name, shown in checked["colored"].items():
        assert shown["color"] == pytest.approx(shown["expected"], abs=1e-6), name
    assert len(checked["untouched"]) == checked["unchecked"] == 8  # stakes, site, building...
    assert set(project["loaded"]["shading"].values()) <= {"MATERIAL", "TEXTURE"}  # Bonsai's
    assert set(checked["shading"].values()) == {"OBJECT"}
    # The frame is an Empty in Bonsai: its planned outline, a curve in its colour, marks it.
    assert checked["frame_object"] == "EMPTY" and checked["frame_state"] == "near"
    assert checked["marker"]["type"] == "CURVE"
    assert checked["marker"]["color"] == pytest.approx([1.0, 0.45, 0.0, 1.0], abs=1e-6)


def _colours(png: str) -> dict:
    import cv2

    # By hue, not brightness: Workbench's studio light leaves faces turned away dark.
    image = cv2.imread(png)[:, :, ::-1].astype(int)
    r, g, b = image[..., 0], image[..., 1], image[..., 2]
    return {
        "green": float(((g > 25) & (g > 1.8 * r) & (g > 1.8 * b)).mean()),
        "amber": float(((r > 40) & (r > 1.3 * g) & (g > 2 * b)).mean()),
    }


def test_the_colours_show_in_bonsais_view(project):
    before, after = project["before"], project["check"]
    assert (before["color_type"], after["color_type"]) == ("MATERIAL", "OBJECT")
    unchanged = _colours(before["png"])  # Bonsai's own look: grey members
    assert unchanged["green"] < 0.001 and unchanged["amber"] < 0.001
    seen = _colours(after["png"])
    assert seen["green"] > 0.01 and seen["amber"] > 0.001  # rails and studs, the stud 27 mm off


def test_write_puts_the_pset_on_bonsais_file_and_in_its_pset_panel(project):
    written = project["written"]
    assert (
        set(written["on_live_file"]) == set(written["expected"]) and len(written["expected"]) == 6
    )
    for global_id, expected in written["expected"].items():
        pset = written["on_live_file"][global_id]
        # The pset holds figures rounded to 0.1 mm (0.0001 in this metre model).
        assert pset["HausdorffDistance"] == pytest.approx(expected["HausdorffDistance"], abs=5e-5)
        assert pset["Verdict"] == expected["Verdict"]
    # Bonsai's Object Properties panel (the frame active) lists it at once, no refresh needed.
    assert PSET not in written["panel_before"]
    assert written["panel"][PSET]["HausdorffDistance"] == pytest.approx(
        written["expected"][RECTANGLE]["HausdorffDistance"], abs=5e-5
    )


def test_bonsai_knows_the_project_has_unsaved_changes_after_the_write(project):
    written = project["written"]
    assert not written["dirty_before"] and written["dirty"]
    assert written["history"] == [0, 1]  # one step of Bonsai's IFC history


def test_one_undo_takes_the_write_back(project):
    undone = project["undone"]
    assert all(pset is None for pset in undone["on_live_file"].values())
    assert not undone["dirty"] and undone["history"] == 0
    assert undone["results_listed"] == 6  # the check itself stays


def test_saving_over_the_open_project_or_an_input_is_refused(project):
    refused = project["refused"]
    assert "is Bonsai's open project; save it with Bonsai's own Save" in refused["project"]
    assert "would overwrite an input" in refused["input"]
    assert refused["unchanged"]  # the project file's bytes and mtime


def test_after_save_as_a_write_lands_in_bonsais_file_and_on_disk(project):
    saved = project["saved_as"]
    assert saved["new_file"] and saved["path"] == saved["saved"]  # Bonsai reloaded its file
    expected = project["written"]["expected"]
    for where in ("on_live_file", "on_disk"):
        for global_id, values in expected.items():
            pset = saved[where][global_id]
            assert pset is not None, (where, global_id)
            assert pset["HausdorffDistance"] == pytest.approx(values["HausdorffDistance"], abs=5e-5)
    assert saved["old_project_untouched"]


def test_a_plan_changed_under_the_results_is_not_written(project):
    changed = project["changed"]
    assert "the plan changed since the check (stud 2: moved" in changed["write"]
    assert "run Check again" in changed["write"]
    history_before, history_after = changed["history"]
    assert not changed["dirty"] and history_after == history_before  # refused before the edit


def test_clear_gives_back_colours_shading_and_what_isolate_hid(project):
    cleared = project["cleared"]
    assert len(cleared["hidden_by_isolate"]) == 8  # the unchecked: stakes and spatial elements
    assert cleared["hidden_after"] == []
    assert cleared["shading"] == project["loaded"]["shading"]
    assert cleared["changed_colors"] == [] and cleared["framevision_objects"] == []


def test_far_model_scene_origin_is_bonsais_false_origin(far):
    georeference, scale = far["georeference"], far["unit_scale"]
    assert georeference["has_blender_offset"]
    origin = np.array([float(georeference[f"blender_offset_{a}"]) for a in "xyz"]) * scale
    turn = math.atan2(
        float(georeference["blender_x_axis_ordinate"]),
        float(georeference["blender_x_axis_abscissa"]),
    )
    transform = np.array(far["transform"])
    assert np.allclose(transform[:3, :3] @ origin + transform[:3, 3], 0.0, atol=1e-9)
    assert math.degrees(math.atan2(-transform[0, 1], transform[0, 0])) == pytest.approx(
        -math.degrees(turn), abs=1e-12
    )
    assert far["described"] == (
        f"scene origin at project {(origin.round(3) + 0.0).tolist()} m, "
        f"turned {math.degrees(turn):.6g}° about the vertical"
    )


def test_far_model_every_element_lands_on_bonsais_meshes_within_1_mm(far):
    elements = far["elements"]
    assert len(elements) == 8 and far["without_body"] == ["IfcAnnotation 1jkJR2yV94xeQKZO34YBI4"]
    assert {e["class"] for e in elements} >= {"IfcBuildingElementProxy", "IfcSlab", "IfcWindow"}
    for element in elements:  # Bonsai's vertices on the plan's surfaces
        assert element["bonsai_on_plan"] < 0.001, element
    for element in elements:  # the plan's points on Bonsai's surfaces
        if element["global_id"] not in ARCS:
            assert element["plan_on_bonsai"] < 0.001, element
    # Curved faces: Bonsai meshes an arc in chords of up to its angular tolerance, which cut
    # inside the arc by up to r (1 - cos(a / 2)); the library's finer points stand that far
    # off Bonsai's chords. Nearest *vertices* were what read 87 mm and 5.9 mm.
    angular = far["deflection"][1]
    for element in elements:
        radius = ARCS.get(element["global_id"])
        if radius is not None:
            assert 0.0005 < element["plan_on_bonsai"] < radius * (1 - math.cos(angular / 2))
            assert element["nearest_vertex"] > 0.005


def test_without_a_bonsai_project_the_addon_checks_on_its_own_on_blender_4_2(far):
    from blender_addon import core
    from fv_bim.model import open_model
    from fv_samples import sample_path

    standalone = far["standalone"]
    assert not standalone["bonsai"] and len(standalone["plan"]) == 4  # the frame's members
    session = core.Session()  # the same check here, bpy 5.0's environment
    session.use_model(open_model(sample_path("square_extrusion.ifc")))
    session.load_capture(sample_path("captures/square_ok.npz"))
    session.register(None, sample_path("captures/square_ok.obs.csv"))
    run = session.check(["2wm$rOUkDVYxf97ugwTJKF"], tolerance=0.02)
    assert set(standalone["results"]) == {c.global_id for c in run.all_checks}
    for check in run.all_checks:
        hausdorff, verdict, state = standalone["results"][check.global_id]
        assert hausdorff == pytest.approx(check.deviation.hausdorff, abs=1e-6)  # float32 prop
        assert (verdict, state) == (check.deviation.verdict, core.color_state(check.deviation))
