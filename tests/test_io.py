"""Outputs are written atomically, and a set of outputs all or not at all."""

from __future__ import annotations

import pytest

from fv_vision.errors import OutputError
from fv_vision.output import all_or_nothing, write_text


def test_a_failure_part_way_leaves_no_output_and_the_old_ones_untouched(tmp_path):
    first, second = tmp_path / "a.json", tmp_path / "b.html"
    first.write_text("old")
    with pytest.raises(RuntimeError), all_or_nothing([first, second]) as temps:
        write_text(temps[0], "new")
        raise RuntimeError("the second writer failed")
    assert first.read_text() == "old" and not second.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json"]


def test_all_outputs_appear_together(tmp_path):
    paths = [tmp_path / "a.json", tmp_path / "b.html"]
    with all_or_nothing(paths) as temps:
        for temp, text in zip(temps, ("1", "2"), strict=True):
            write_text(temp, text)
        assert not any(p.exists() for p in paths)
    assert [p.read_text() for p in paths] == ["1", "2"]


def test_an_output_over_an_input_or_twice_is_refused(tmp_path):
    source = tmp_path / "in.ifc"
    source.write_text("plan")
    with pytest.raises(OutputError, match="overwrite an input"):
        write_text(source, "x", inputs=(source,))
    with (
        pytest.raises(OutputError, match="different files"),
        all_or_nothing([tmp_path / "x", tmp_path / "x"]),
    ):
        pass
    assert source.read_text() == "plan"


def test_outputs_get_ordinary_permissions(tmp_path):
    path = write_text(tmp_path / "out.txt", "x")
    assert path.stat().st_mode & 0o044 == 0o044  # readable by others, unlike a mkstemp file


def test_an_input_named_like_a_temporary_output_is_neither_written_nor_removed(tmp_path):
    # The earlier scheme staged o.ifc as ".o.partial.ifc", input or not, and removed it.
    import shutil
    import subprocess
    import sys

    from conftest import SAMPLE_MODELS

    plan = tmp_path / ".o.partial.ifc"
    shutil.copy(SAMPLE_MODELS / "square_extrusion.ifc", plan)
    before = plan.read_bytes()
    done = subprocess.run(
        [sys.executable, "-m", "fv_bim.cli", "check", str(plan),
         str(SAMPLE_MODELS / "captures" / "square_ok.npz"), "--element", "2wm$rOUkDVYxf97ugwTJKF",
         "--obs", str(SAMPLE_MODELS / "captures" / "square_ok.obs.csv"),
         "--out", str(tmp_path / "o.ifc")],
        capture_output=True, text=True,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert plan.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == [".o.partial.ifc", "o.ifc"]


def test_a_writer_failing_on_its_temporary_is_reported_under_the_output_name(tmp_path):
    out = tmp_path / "report.json"
    with pytest.raises(OutputError) as caught:
        with all_or_nothing([out]) as (temp,):
            raise OutputError(f"{temp}: holds a number that is not finite.")
    assert str(caught.value) == f"{out}: holds a number that is not finite."
    assert list(tmp_path.iterdir()) == []


def test_a_wrong_ifc_suffix_is_refused_at_once_by_its_own_name(tmp_path):
    import subprocess
    import sys

    from conftest import SAMPLE_MODELS

    done = subprocess.run(
        [sys.executable, "-m", "fv_bim.cli", "check", str(SAMPLE_MODELS / "square_extrusion.ifc"),
         str(SAMPLE_MODELS / "captures" / "square_ok.npz"), "--element", "2wm$rOUkDVYxf97ugwTJKF",
         "--obs", str(SAMPLE_MODELS / "captures" / "square_ok.obs.csv"),
         "--out", str(tmp_path / "out.txt")],
        capture_output=True, text=True,
    )  # fmt: skip
    assert done.returncode == 2
    assert done.stderr == f"error: {tmp_path / 'out.txt'}: the output IFC must be a .ifc file.\n"
    assert list(tmp_path.iterdir()) == []


def test_arrays_are_written_exactly_and_a_nan_is_refused_with_nothing_written(tmp_path):
    """fv points --json writes numpy arrays by orjson: numbers round-trip exactly."""
    import json

    import numpy as np

    from fv_vision.output import write_json_arrays

    rng = np.random.default_rng(1)
    points = rng.normal(scale=1e6, size=(50, 3)) * np.float64(1 / 3)
    out = tmp_path / "p.json"
    write_json_arrays(out, {"elements": [{"points": points, "name": "Stendere"}]})
    read = json.loads(out.read_text())
    assert np.array_equal(np.array(read["elements"][0]["points"]), points)
    assert read["elements"][0]["name"] == "Stendere"
    # A slice or a transpose is not C-contiguous, which orjson does not write itself.
    write_json_arrays(tmp_path / "t.json", {"x": points.T[:, ::2]})
    assert np.array_equal(
        np.array(json.loads((tmp_path / "t.json").read_text())["x"]), points.T[:, ::2]
    )
    points[3, 1] = np.nan
    with pytest.raises(OutputError, match="p2.json: holds a number that is not finite"):
        write_json_arrays(tmp_path / "p2.json", {"elements": [{"points": points}]})
    with pytest.raises(OutputError, match="p3.json: holds a number that is not finite"):
        write_json_arrays(tmp_path / "p3.json", {"scale": np.float32("nan")})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.json", "t.json"]
