"""Stakes found by their AprilTag markers: ``fv observe`` and ``fv check`` without --obs."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from conftest import SAMPLE_MODELS

from fv_bim import cli
from fv_bim.georef import stakes_from_model
from fv_bim.model import open_model
from fv_bim.simulate import CameraPose, camera_facing, simulate
from fv_bim.stakes import read_observations
from fv_vision.capture import load_capture, save_capture

MODEL = SAMPLE_MODELS / "square_extrusion.ifc"
ELEMENT = "2wm$rOUkDVYxf97ugwTJKF"


@pytest.fixture(scope="module")
def tagged(tmp_path_factory):
    """A simulated capture of the square frame 1.5 m away whose five stakes carry tags."""
    folder = tmp_path_factory.mktemp("tags")
    model = open_model(MODEL)
    stakes = stakes_from_model(model)
    markers = {name: 10 + k for k, name in enumerate(stakes)}
    camera = CameraPose(camera_facing(model, ELEMENT, distance=1.5), frames=10, seed=3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = simulate(model, [ELEMENT], camera, markers=markers)
    capture = save_capture(sim.scene.capture, folder / "tags.npz")
    rows = [f"{n},{x!r},{y!r},{z!r},{markers[n]}" for n, (x, y, z) in stakes.items()]
    csv = folder / "stakes.csv"
    csv.write_text("name,x,y,z,marker\n" + "\n".join(rows) + "\n")
    return sim, capture, csv, folder


def test_fv_observe_finds_the_tagged_stakes_to_a_fraction_of_a_pixel(tagged, capsys):
    sim, capture, csv, folder = tagged
    out, overlay = folder / "obs.csv", folder / "found.png"
    status = cli.main(["observe", str(capture), "--stakes", str(csv), "-o", str(out),
                       "--overlay", str(overlay)])  # fmt: skip
    assert status == 0
    found = read_observations(out)
    visible = {n for n, reason in sim.hidden.items()} ^ set(sim.stakes)
    assert set(found.values) <= visible and len(found.values) >= 3
    for name, pixel in found.values.items():
        assert np.linalg.norm(pixel - sim.observations[name]) < 0.3, name
    assert overlay.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "marker stakes found in the infrared image" in capsys.readouterr().out


def test_fv_check_finds_the_markers_when_no_observations_are_given(tagged, capsys):
    _, capture, csv, folder = tagged
    args = ["check", str(MODEL), str(capture), "--stakes", str(csv), "--element", ELEMENT,
            "--out", str(folder / "checked.ifc"), "--report", str(folder / "r.json")]  # fmt: skip
    assert cli.main(args) == 0
    printed = capsys.readouterr().out
    assert "PASS: every checked element is within tolerance" in printed


def test_markers_asked_for_without_infrared_or_colour_is_one_sentence(tagged, tmp_path, capsys):
    import dataclasses

    _, capture, csv, _ = tagged
    bare = dataclasses.replace(load_capture(capture), ir=None, color=None)
    path = save_capture(bare, tmp_path / "bare.npz")
    status = cli.main(["observe", str(path), "--stakes", str(csv), "-o", str(tmp_path / "o.csv")])
    assert status == 2
    err = capsys.readouterr().err
    assert "neither an infrared nor a colour image" in err and "Traceback" not in err
    assert not (tmp_path / "o.csv").exists()


def test_fv_check_with_neither_observations_nor_stakes_uses_the_models_tagged_stakes(
    tmp_path, capsys
):
    # The sample models' stake annotations name their tags (FV_Stake.Marker) and the sample
    # captures show them: the "done" command, with no observations file at all.
    out = tmp_path / "checked.ifc"
    capture = SAMPLE_MODELS / "captures" / "square_ok.npz"
    assert (
        cli.main(["check", str(MODEL), str(capture), "--element", ELEMENT, "--out", str(out)]) == 0
    )
    printed = capsys.readouterr().out
    assert "registration: 4 stakes" in printed and "PASS" in printed
    assert open_model(out).by_guid(ELEMENT) is not None


def test_tags_the_stakes_do_not_carry_are_refused_in_one_sentence(tagged, capsys):
    _, capture, _, folder = tagged  # tags 10 to 14; the model's stakes carry 1 to 4
    args = ["check", str(MODEL), str(capture), "--element", ELEMENT,
            "--out", str(folder / "none.ifc")]  # fmt: skip
    assert cli.main(args) == 2
    err = capsys.readouterr().err
    assert "found 0 of the 4 stakes' markers" in err and "Traceback" not in err
    assert not (folder / "none.ifc").exists()


def test_fv_register_finds_the_markers_when_no_observations_are_given(tagged, capsys):
    _, capture, csv, folder = tagged
    out = folder / "t.json"
    assert cli.main(["register", str(capture), "--stakes", str(csv), "--json", str(out)]) == 0
    assert "stakes used" in capsys.readouterr().out
    assert out.is_file()


def test_fv_observe_lists_every_tag_and_writes_their_camera_points(tagged, capsys):
    from fv_vision.transforms import apply, invert

    sim, capture, csv, folder = tagged
    assert cli.main(["observe", str(capture)]) == 0
    printed = capsys.readouterr().out
    assert "tags found in the infrared image" in printed and "tag 10" in printed
    points = folder / "points.csv"
    assert cli.main(["observe", str(capture), "--stakes", str(csv), "--points", str(points)]) == 0
    found = read_observations(points)
    assert found.kind == "camera" and len(found.values) >= 3
    to_camera = invert(sim.camera.matrix)
    for name, point in found.values.items():
        truth = apply(to_camera, sim.stakes[name][None])[0]
        # The plane over the tag, met by its centre's ray: within a few millimetres at 1.5 m.
        assert np.linalg.norm(point - truth) < 0.004, name


def test_observe_outputs_that_name_stakes_need_the_stakes_csv(tagged, capsys):
    _, capture, _, folder = tagged
    assert cli.main(["observe", str(capture), "-o", str(folder / "o.csv")]) == 2
    assert "give --stakes S.csv" in capsys.readouterr().err
    assert not (folder / "o.csv").exists()


def test_tag_points_from_crops_equal_those_from_the_whole_filtered_depth(tagged):
    from fv_bim.find_stakes import find_stakes, marker_points
    from fv_bim.stakes import read_stake_markers
    from fv_vision.filters import filter_capture
    from fv_vision.markers import marker_point

    _, path, csv, _ = tagged
    capture = load_capture(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        found = find_stakes(capture, read_stake_markers(csv))
    whole = filter_capture(capture)
    points = marker_points(capture, found)
    assert set(points) == set(found.markers)
    for name, (point, sigma) in points.items():
        expected, expected_sigma = marker_point(whole, capture.intrinsics, found.markers[name])
        np.testing.assert_allclose(point, expected, atol=1e-9)
        assert sigma == pytest.approx(expected_sigma, rel=1e-9)


def test_a_tag_whose_depth_fits_no_plane_is_named_and_the_others_kept(tagged, capsys):
    import dataclasses

    sim, path, csv, folder = tagged
    capture = load_capture(path)
    from fv_bim.stakes import read_stake_markers

    markers = read_stake_markers(csv)
    name = next(n for n in markers if n not in sim.hidden)
    u, v = np.round(sim.observations[name]).astype(int)
    depth = capture.depth.copy()
    depth[:, v - 30 : v + 30, u - 30 : u + 30] = 0  # no depth over that stake's tag
    holed = save_capture(dataclasses.replace(capture, depth=depth), folder / "holed.npz")
    points = folder / "holed_points.csv"
    out = folder / "holed_obs.csv"
    args = ["observe", str(holed), "--stakes", str(csv), "-o", str(out), "--points", str(points)]
    assert cli.main(args) == 0
    err = capsys.readouterr().err
    assert f"stake {name!r}" in err and "no 3D point from its tag" in err
    assert name in read_observations(out).values  # its pixel is still observed
    assert name not in read_observations(points).values


def test_a_models_stake_marker_that_is_no_tag_id_is_refused(tmp_path):
    import ifcopenshell.api.pset
    import ifcopenshell.util.element

    from fv_bim.georef import stake_markers_from_model
    from fv_vision.errors import StakeError

    model = open_model(MODEL)
    assert stake_markers_from_model(model) == {"S1": 1, "S2": 2, "S3": 3, "S4": 4}
    stake = next(a for a in model.file.by_type("IfcAnnotation") if a.Name == "S2")
    pset = model.file.by_id(ifcopenshell.util.element.get_pset(stake, "FV_Stake")["id"])
    ifcopenshell.api.pset.edit_pset(model.file, pset=pset, properties={"Marker": 1})
    with pytest.raises(StakeError, match="marker 1 is on stake 'S1' and on stake 'S2'"):
        stake_markers_from_model(model)
    ifcopenshell.api.pset.edit_pset(model.file, pset=pset, properties={"Marker": 900})
    with pytest.raises(StakeError, match="FV_Stake.Marker 900; expected an AprilTag 36h11 id"):
        stake_markers_from_model(model)
