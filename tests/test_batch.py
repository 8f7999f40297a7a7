"""``fv batch``: a manifest of simulated captures of a ten-panel house, checked on local
processes and on a ``distributed.LocalCluster``, each element's views fused.

One set of inputs serves every test: the house IFC and three simulated captures of one panel
(from the left, the front, the right; independent sensor noise and stakes' pixels) built
12 mm off along project x (tests/benchmarks/bench_batch.py builds them). What is checked is
what a user relies on: the same figures both ways, a re-run that checks nothing again, bad
captures reported with the others checked, a duplicate checked once, a dying worker
reported, the fused band narrower by about 1/√3 and holding the truth, the exit statuses.
"""

from __future__ import annotations

import json
import math
import os
import shutil

import numpy as np
import pytest
from benchmarks.bench_batch import make_house, three_views

import fv_bim.cli as cli
from fv_bim import batch_check
from fv_bim.batch import CACHE_FOLDER, run_batch
from fv_bim.model import open_model
from fv_bim.writeback import read_deviation

SHIFT = np.array([0.012, 0.0, 0.0])


@pytest.fixture(scope="module")
def views(tmp_path_factory):
    """(folder, manifest, panel GUID) of the three views; copied per test from here."""
    folder = tmp_path_factory.mktemp("batch")
    panels = make_house(folder / "house.ifc")
    panel = panels["S"][0]
    manifest = three_views(folder / "house.ifc", panel, folder, shift=SHIFT, frames=3)
    return folder, manifest, panel


@pytest.fixture
def day(views, tmp_path):
    """A fresh copy of the inputs (no cache), and a function writing a manifest of entries."""
    source, manifest, panel = views
    for item in source.iterdir():
        if item.is_file():
            shutil.copy(item, tmp_path / item.name)
    entries = json.loads(manifest.read_text())["captures"]

    def write(captures=None, name="manifest.json"):
        path = tmp_path / name
        data = {"model": "house.ifc", "tolerance": "20mm", "captures": captures or entries}
        path.write_text(json.dumps(data))
        return path

    return tmp_path, write, entries, panel


def figures(result) -> dict:
    return {
        e.global_id: (e.deviation.verdict, e.deviation.hausdorff, *e.deviation.offset)
        for e in result.elements
    }


def test_local_processes_and_local_cluster_give_the_same_results(day):
    folder, write, _, panel = day
    manifest = write()
    local = run_batch(manifest, out=folder / "local.ifc", progress=False, workers=2)
    shutil.rmtree(folder / CACHE_FOLDER)
    dask = run_batch(
        manifest, out=folder / "dask.ifc", progress=False, scheduler="local", workers=2
    )
    assert [c.status for c in dask.captures] == ["checked"] * 3
    a, b = figures(local), figures(dask)
    assert a.keys() == b.keys() and panel in a and len(a) > 1  # the panel and its members
    for global_id, values in a.items():
        assert values[0] == b[global_id][0]
        np.testing.assert_allclose(values[1:], b[global_id][1:], atol=1e-9)


def test_three_views_fuse_to_a_narrower_band_that_holds_the_truth(day):
    folder, write, _, panel = day
    result = run_batch(write(), out=folder / "out.ifc", progress=False, workers=2)
    fused = result.element(panel)
    singles = np.array([view.uncertainty for view in fused.views])
    assert len(fused.views) == 3 and fused.combined == (0, 1, 2), fused.disagreement
    assert fused.deviation.uncertainty == pytest.approx(1 / math.sqrt(np.sum(singles**-2.0)))
    assert 0.45 < fused.deviation.uncertainty / singles.mean() < 0.7  # about 1/sqrt(3)
    assert np.linalg.norm(fused.deviation.offset - SHIFT) <= fused.deviation.uncertainty
    written = read_deviation(open_model(folder / "out.ifc"), panel)
    assert written["Method"].endswith("fused from 3 views")
    assert written["DeviationUncertainty"] == pytest.approx(fused.deviation.uncertainty, abs=1e-4)
    assert written["OffsetX"] == pytest.approx(fused.deviation.offset[0], abs=1e-4)


def test_a_rerun_takes_every_capture_from_the_cache(day, monkeypatch):
    folder, write, _, _ = day
    manifest = write()
    first = run_batch(manifest, out=folder / "one.ifc", progress=False, workers=2)

    def refuse(task):
        raise AssertionError(f"{task.name} was checked again")

    monkeypatch.setattr(batch_check, "check_task", refuse)
    again = run_batch(manifest, out=folder / "two.ifc", progress=False, workers=2)
    assert [c.status for c in again.captures] == ["cached"] * 3
    assert figures(again) == figures(first)


def test_broken_missing_and_duplicate_captures(day):
    folder, write, entries, panel = day
    (folder / "broken.npz").write_bytes(b"not a capture")
    manifest = write(
        [
            *entries,
            {"capture": "missing.npz", "obs": "v0.obs.csv"},
            {"capture": "broken.npz", "obs": "v0.obs.csv"},
            entries[1],
        ]
    )
    result = run_batch(
        manifest, out=folder / "out.ifc", html=folder / "index.html", progress=False, workers=2
    )
    statuses = [c.status for c in result.captures]
    assert statuses == ["checked", "checked", "checked", "failed", "failed", "duplicate"]
    assert "missing.npz" in result.captures[3].error and "broken.npz" in result.captures[4].error
    assert result.captures[5].duplicate_of == 1
    assert len(result.element(panel).views) == 3  # the duplicate is not a fourth view
    assert result.exit_status() == 1
    page = (folder / "index.html").read_text()
    assert "broken.npz" in page and "failed" in page
    first_report = result.captures[0].report
    assert first_report and os.path.isfile(first_report)


def test_every_element_the_capture_sees(day):
    folder, write, entries, panel = day
    seen = [{k: v for k, v in entries[1].items() if k != "elements"}]
    result = run_batch(write(seen), out=folder / "out.ifc", progress=False, workers=1)
    assemblies = [e.global_id for e in result.elements if e.ifc_class == "IfcElementAssembly"]
    assert assemblies == [panel]  # the panel in front; its neighbours are out of view


def _dies_on_v1(task):
    if task.name == "v1.npz":
        os._exit(3)
    return _check_task(task)


_check_task = batch_check.check_task


def test_a_worker_that_dies_is_retried_once_then_reported(day, monkeypatch):
    folder, write, _, panel = day
    monkeypatch.setattr(batch_check, "check_task", _dies_on_v1)
    result = run_batch(write(), out=folder / "out.ifc", progress=False, workers=2)
    by_name = {c.capture: c for c in result.captures}
    assert by_name["v1.npz"].status == "failed" and "died twice" in by_name["v1.npz"].error
    assert by_name["v0.npz"].status == by_name["v2.npz"].status == "checked"
    assert len(result.element(panel).views) == 2
    assert result.exit_status() == 1


def test_cli_exit_statuses_and_outputs(day, capsys):
    folder, write, entries, panel = day
    out, report = folder / "out.ifc", folder / "r.json"
    status = cli.main(
        [
            "batch",
            str(write()),
            "--out",
            str(out),
            "--report",
            str(report),
            "--quiet",
            "--workers",
            "2",
        ]
    )
    written = json.loads(report.read_text())
    verdict = written["elements"][0]["Verdict"]
    assert status == (0 if all(e["Verdict"] == "PASS" for e in written["elements"]) else 1)
    assert written["summary"]["checked"] == 3 and verdict in ("PASS", "FAIL", "INCONCLUSIVE")
    assert read_deviation(open_model(out), panel) is not None

    nothing = write([{"capture": "missing.npz"}], name="nothing.json")
    capsys.readouterr()
    assert cli.main(["batch", str(nothing), "--out", str(folder / "none.ifc"), "--quiet"]) == 2
    assert not (folder / "none.ifc").exists()
    assert "missing.npz" in capsys.readouterr().err

    bad = folder / "bad.yaml"
    bad.write_text("model: house.ifc\ncaptures: []\n")
    assert cli.main(["batch", str(bad), "--out", str(folder / "bad.ifc")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "field 'captures'" in err[0]


def test_the_bundled_sample_manifest_checks_the_square_frame_with_its_tags(tmp_path, capsys):
    from conftest import SAMPLE_MODELS

    out = tmp_path / "checked.ifc"
    args = ["batch", str(SAMPLE_MODELS / "square_day.yaml"), "--out", str(out), "--quiet"]
    assert cli.main(args) == 0, capsys.readouterr().err
    frame = read_deviation(open_model(out), "2wm$rOUkDVYxf97ugwTJKF")
    assert frame["Verdict"] == "PASS" and frame["HausdorffDistance"] < 0.02


def test_a_capture_sees_the_panels_that_face_it_and_leaves_oblique_ones(tmp_path, monkeypatch):
    """Without `elements`, a capture checks the frames it sees well: in the image, and within
    MAX_SEEN_INCIDENCE_DEG of facing it; a panel walked round to 45° is left out, though all
    of it is in view."""
    from fv_bim.results import Registration
    from fv_bim.simulate import CameraPose, camera_facing

    house = tmp_path / "house.ifc"
    panels = make_house(house)
    model = open_model(house)
    panel = panels["S"][1]
    for yaw, expected in ((0.0, True), (20.0, True), (45.0, False), (-45.0, False)):
        matrix = camera_facing(model, panel, distance=3.0, yaw_deg=yaw)
        camera = CameraPose(matrix, width=848, height=480)
        registration = Registration(matrix, 0.0, {})
        seen = batch_check.seen_elements(model, camera.intrinsics, registration)
        assert (panel in seen) is expected, yaw
        with monkeypatch.context() as patch:  # the image rules alone take every one of them
            patch.setattr(batch_check, "MAX_SEEN_INCIDENCE_DEG", 90.0)
            assert panel in batch_check.seen_elements(model, camera.intrinsics, registration)
