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
