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


def test_a_check_without_observations_or_a_stakes_csv_is_refused(tagged, capsys):
    _, capture, _, folder = tagged
    args = ["check", str(MODEL), str(capture), "--element", ELEMENT,
            "--out", str(folder / "none.ifc")]  # fmt: skip
    assert cli.main(args) == 2
    assert "no observations" in capsys.readouterr().err
    assert not (folder / "none.ifc").exists()
