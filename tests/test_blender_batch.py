"""``python blender_addon/batch.py -- ...`` (the headless Blender check) through its real entry:
exit codes 0, 1 and 2 as ``fv check``, the IFC, the .blend and the render."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import REPO, SAMPLE_MODELS

pytest.importorskip("bpy", reason="the bpy module (pip install bpy==5.0.*) is not installed")

CAPTURES = SAMPLE_MODELS / "captures"
BATCH = REPO / "blender_addon" / "batch.py"


def batch(*args, tmp_path) -> subprocess.CompletedProcess:
    env = dict(
        os.environ,
        BLENDER_USER_RESOURCES=str(tmp_path / "res"),
        XDG_CACHE_HOME=str(tmp_path / "cache"),
    )
    return subprocess.run(
        [sys.executable, str(BATCH), "--", *map(str, args)],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


def sample(name: str, model: str, guid: str) -> list:
    return [
        SAMPLE_MODELS / model,
        CAPTURES / f"{name}.npz",
        "--obs",
        CAPTURES / f"{name}.obs.csv",
        "--element",
        guid,
    ]


@pytest.fixture(scope="module")
def passed(tmp_path_factory):
    """The square sample checked with every output asked for."""
    tmp = tmp_path_factory.mktemp("batch")
    outputs = {
        "ifc": tmp / "square.ifc",
        "blend": tmp / "square.blend",
        "png": tmp / "square.png",
        "report": tmp / "square.json",
    }
    done = batch(
        *sample("square_ok", "square_extrusion.ifc", "2wm$rOUkDVYxf97ugwTJKF"),
        "--out",
        outputs["ifc"],
        "--blend",
        outputs["blend"],
        "--render",
        outputs["png"],
        "--report",
        outputs["report"],
        tmp_path=tmp,
    )
    return done, outputs


def test_exit_0_within_tolerance_writes_ifc_blend_and_render(passed):
    done, outputs = passed
    assert done.returncode == 0, done.stderr[-2000:]
    assert "PASS" in done.stdout
    for path in outputs.values():
        assert path.is_file() and path.stat().st_size > 0
    from fv_bim.model import open_model
    from fv_bim.writeback import read_deviation

    assert (
        read_deviation(open_model(outputs["ifc"]), "2wm$rOUkDVYxf97ugwTJKF")["WithinTolerance"]
        is True
    )


def test_the_render_is_the_coloured_frame_not_a_blank(passed):
    import cv2

    image = cv2.imread(str(passed[1]["png"]))[:, :, ::-1].astype(int)
    assert image.shape == (272, 480, 3)
    green = (image[..., 1] > image[..., 0] + 40) & (image[..., 1] > image[..., 2] + 40)
    blue = (image[..., 2] > image[..., 0] + 60) & (image[..., 2] > image[..., 1] + 30)
    assert green.mean() > 0.02 and blue.sum() > 50  # planned frame and the as-built outline


def test_the_blend_reopens_with_the_scene(passed):
    import bpy

    bpy.ops.wm.open_mainfile(filepath=str(passed[1]["blend"]))
    names = set(bpy.data.objects.keys())
    assert {
        "FV camera",
        "FV as-built square frame",
        "FV plane square frame",
        "IfcMember/stud 1",
    } <= names
    assert bpy.context.scene.camera.name == "FV camera"
    stud = np.array(bpy.data.objects["IfcMember/stud 1"].color)
    assert stud[1] > 0.5 > stud[0]  # green
    bpy.ops.wm.read_factory_settings(use_empty=True)


def test_exit_1_when_an_element_is_beyond_tolerance(tmp_path):
    done = batch(
        *sample("rectangle_stud_25mm", "rectangle_extrusion.ifc", "0phgXNje1PWPPAgyrtMffC"),
        "--out",
        tmp_path / "rect.ifc",
        tmp_path=tmp_path,
    )
    assert done.returncode == 1, done.stderr[-2000:]
    assert "FAIL" in done.stdout and (tmp_path / "rect.ifc").is_file()


@pytest.mark.parametrize(
    "change, expected",
    [
        (["--tolerance=-5mm"], "--tolerance"),
        (["--out", "{tmp}/missing/out.ifc"], "does not exist"),
        (["--render", "{tmp}/view.jpg"], "--render"),
    ],
)
def test_exit_2_on_bad_input_with_one_sentence_and_nothing_written(change, expected, tmp_path):
    args = sample("square_ok", "square_extrusion.ifc", "2wm$rOUkDVYxf97ugwTJKF")
    args += ["--out", tmp_path / "out.ifc", "--blend", tmp_path / "out.blend"]
    args += [c.format(tmp=tmp_path) for c in change]
    done = batch(*args, tmp_path=tmp_path)
    assert done.returncode == 2
    message = done.stderr.strip().splitlines()
    assert len(message) == 1 and expected in message[0] and "Traceback" not in done.stderr
    assert not [p for p in tmp_path.iterdir() if p.suffix in (".ifc", ".blend", ".png", ".jpg")]


def test_script_arguments_under_blender_and_python():
    import doctest

    import blender_addon.batch

    assert doctest.testmod(blender_addon.batch).failed == 0
    assert blender_addon.batch.script_args(["blender", "-b", "-P", "batch.py"]) == [
        "-b",
        "-P",
        "batch.py",
    ]
