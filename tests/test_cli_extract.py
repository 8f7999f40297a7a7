"""``fv extract`` through its real entry point: the printed outline, the JSON, the overlay, errors."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import cv2
import numpy as np
import pytest
from conftest import SAMPLE_MODELS

from fv_bim import cli
from fv_vision.overlay import render_overlay

CAPTURE = SAMPLE_MODELS / "captures" / "square_ok.npz"
SEED = "528,339"  # on the bottom rail of the square frame (manifest.json)


def test_prints_the_frames_corners_in_millimetres(capsys):
    assert cli.main(["extract", str(CAPTURE), "--seed", SEED]) == 0
    out = capsys.readouterr().out
    assert "outer: 4 corners" in out and "hole 1: 4 corners" in out and "hole 2" not in out
    # The frame stands 1.5 m from the camera (read as a number: never the formatted bytes).
    (d,) = re.findall(r"\bd (-?[\d.]+) mm", out)
    assert float(d) == pytest.approx(1500.0, abs=1.0)


def test_writes_the_outline_json_of_the_design_and_an_overlay(tmp_path, capsys):
    out_json, out_png = tmp_path / "o.json", tmp_path / "o.png"
    status = cli.main(
        [
            "extract",
            str(CAPTURE),
            "--seed",
            SEED,
            "--json",
            str(out_json),
            "--overlay",
            str(out_png),
        ]
    )
    assert status == 0
    data = json.loads(out_json.read_text())
    assert set(data) == {"frame", "units", "seed", "outer", "holes", "plane", "pixels"}
    assert (
        data["frame"] == "camera"
        and data["units"] == "m"
        and set(data["plane"]) == {"normal", "d", "rms"}
    )
    assert len(data["outer"]) == 4 and len(data["holes"]) == 1
    outer = np.array(data["outer"])
    assert np.allclose(np.abs(outer[:, :2]), 0.4, atol=0.006)  # a 0.8 m square, centred
    image = cv2.imread(str(out_png))
    assert image.shape == (480, 848, 3) and image.std() > 20
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o.json", "o.png"]


def test_the_real_d435_recording_is_outlined_and_warns_at_the_border(d435_bag, capsys):
    assert cli.main(["extract", str(d435_bag), "--seed", "560,120"]) == 0
    captured = capsys.readouterr()
    assert "2 frames 640x480" in captured.out
    rms = float(captured.out.split("fit rms ")[1].split(" mm")[0])
    assert rms < 6.0  # the near wall
    assert captured.err.startswith("warning:") and "border" in captured.err


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["missing.npz", "--seed", SEED], "missing.npz"),
        ([str(CAPTURE), "--seed", "9999,5"], "outside"),
        ([str(CAPTURE), "--seed", "1.5,2"], "--seed"),
        ([str(CAPTURE), "--seed", SEED, "--overlay", "OUT/a.foo"], ".png"),
        ([str(CAPTURE), "--seed", SEED, "--json", "OUT"], "is a folder"),
        (
            [str(CAPTURE), "--seed", SEED, "--json", "OUT/x.png", "--overlay", "OUT/x.png"],
            "different",
        ),
        ([str(CAPTURE), "--seed", SEED, "--json", "OUT/no/such/x.json"], "does not exist"),
    ],
)
def test_bad_input_is_one_sentence_exit_2_and_nothing_written(args, message, tmp_path, capsys):
    args = [a.replace("OUT", str(tmp_path)) for a in args]
    assert cli.main(["extract", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1 and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def test_a_capture_that_is_no_archive_is_refused(tmp_path, capsys):
    fake = tmp_path / "fake.npz"
    np.save(tmp_path / "array.npy", np.zeros((2, 2)))
    (tmp_path / "array.npy").rename(fake)
    assert cli.main(["extract", str(fake), "--seed", "1,1"]) == 2
    assert "cannot be read as a numpy .npz archive" in capsys.readouterr().err


def test_fv_extract_runs_as_a_command_and_takes_verbose_after_the_subcommand():
    done = subprocess.run(
        [sys.executable, "-m", "fv_bim.cli", "extract", str(CAPTURE), "--seed", "5,5", "--verbose"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    # (5, 5) is on the wall behind the frame: a plane, but one reaching the border.
    assert done.returncode == 0, done.stderr
    assert "warning:" in done.stderr and "Traceback" not in done.stderr


def test_the_overlay_draws_the_outline_over_the_region():
    depth = np.full((60, 80), 1.0)
    mask = np.zeros((60, 80), bool)
    mask[10:50, 10:70] = True
    square = np.array([[10.0, 10.0], [69.0, 10.0], [69.0, 49.0], [10.0, 49.0]])
    plain = render_overlay(depth, region_mask=mask)
    drawn = render_overlay(depth, region_mask=mask, polygons=[square])
    assert not np.array_equal(plain[30, 30], render_overlay(depth)[30, 30])  # the region is tinted
    assert (
        drawn[10, 40].min() > 200 and plain[10, 40].min() < 200
    )  # a white edge where the polygon runs
    assert np.array_equal(drawn[30, 40], plain[30, 40])  # and nothing inside it
