"""BCF topics of a check (``fv check --bcf``): validated against buildingSMART's XSDs, read back
with IfcOpenShell's ``bcf`` library, and what a coordinator relies on in them."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
import zipfile

import bcf.bcfxml
import cv2
import numpy as np
import pytest
import xmlschema
from conftest import SAMPLE_MODELS, shared_data

from fv_bim.bcf_export import (
    FOV_RANGE_21,
    SNAPSHOT_FILE,
    VERDICT_COLORS,
    VIEWPOINT_FILE,
    camera_view,
    write_bcf,
)
from fv_bim.check import check_files, write_outputs
from fv_vision.capture import load_capture
from fv_vision.errors import FvError

CAPTURES = SAMPLE_MODELS / "captures"
MANIFEST = {e["name"]: e for e in json.loads((CAPTURES / "manifest.json").read_text())["captures"]}
SCHEMAS = {  # the file in a BCF archive → its buildingSMART schema
    "markup.bcf": "markup.xsd",
    ".bcfv": "visinfo.xsd",
    "project.bcfp": "project.xsd",
    "bcf.version": "version.xsd",
    "extensions.xml": "extensions.xsd",
}


def _check(name: str, **options):
    entry = MANIFEST[name]
    return check_files(
        SAMPLE_MODELS / entry["model"],
        CAPTURES / entry["capture"],
        obs_path=CAPTURES / entry["observations"],
        elements=[entry["element"]],
        **options,
    )


@pytest.fixture(scope="module")
def stud_run():
    """The rectangle frame whose centre stud is 25 mm off, checked against 10 mm: some
    elements beyond the tolerance, some inside it."""
    return _check("rectangle_stud_25mm", tolerance=0.01)


@pytest.fixture(scope="module")
def intrinsics():
    return load_capture(
        CAPTURES / MANIFEST["rectangle_stud_25mm"]["capture"], max_frames=1
    ).intrinsics


@pytest.fixture(scope="module", params=["2.1", "3.0"])
def written(request, stud_run, tmp_path_factory):
    model, run = stud_run
    path = tmp_path_factory.mktemp("bcf") / f"issues-{request.param}.bcf"
    topics = write_bcf(run, path, model=model, version=request.param)
    return request.param, path, topics


def _schema(version: str, xsd: str) -> xmlschema.XMLSchema:
    return xmlschema.XMLSchema(str(shared_data(f"bcf-schemas/{version}/{xsd}")))


def test_every_xml_file_is_valid_against_the_official_schema(written):
    version, path, _ = written
    archive = zipfile.ZipFile(path)
    checked = []
    for name in archive.namelist():
        if name.endswith(("/", ".png")):
            continue
        xsd = next(x for suffix, x in SCHEMAS.items() if name.endswith(suffix))
        errors = list(_schema(version, xsd).iter_errors(archive.read(name).decode("utf-8")))
        assert not errors, f"{name}: {errors[0]}"
        checked.append(xsd)
    assert {"markup.xsd", "visinfo.xsd", "project.xsd", "version.xsd"} <= set(checked)


def test_one_topic_per_element_beyond_or_inside_its_tolerance(written, stud_run):
    version, path, _ = written
    _, run = stud_run
    wanted = {
        c.global_id for c in run.all_checks if c.deviation.verdict in ("FAIL", "INCONCLUSIVE")
    }
    assert wanted, "the 25 mm stud should fail a 10 mm tolerance"
    with bcf.bcfxml.load(path) as xml:
        assert xml.version.version_id == version
        selected = []
        for topic in xml.topics.values():
            (viewpoint,) = topic.viewpoints.values()
            selected += viewpoint.get_selected_guids()
        assert sorted(selected) == sorted(wanted)


def test_title_and_description_carry_the_figures(written, stud_run):
    _, path, _ = written
    _, run = stud_run
    checks = {c.global_id: c for c in run.all_checks}
    with bcf.bcfxml.load(path) as xml:
        for topic in xml.topics.values():
            (viewpoint,) = topic.viewpoints.values()
            check = checks[viewpoint.get_selected_guids()[0]]
            dev = check.deviation
            title, text = topic.topic.title, topic.topic.description
            assert check.global_id in title and f"{dev.hausdorff * 1000:.1f} mm" in title
            assert ("beyond 10 mm" in title) == (dev.verdict == "FAIL")
            for figure in (dev.hausdorff, dev.mean, dev.rms, dev.uncertainty, run.registration.rms):
                assert f"{figure * 1000:.1f} mm" in text
            assert f"{100 * dev.coverage:.0f} %" in text and dev.verdict in text
            assert "rectangle_stud_25mm.npz" in text and "rectangle_extrusion.ifc" in text
            assert run.checked_at.isoformat() in text
            assert topic.topic.topic_status == "Open" and topic.topic.topic_type == "Issue"


def test_viewpoint_camera_is_the_registered_capture_camera(written, stud_run, intrinsics):
    version, path, _ = written
    _, run = stud_run
    matrix = run.registration.matrix
    vertical = math.degrees(2 * math.atan(intrinsics.height / (2 * intrinsics.fy)))
    with bcf.bcfxml.load(path) as xml:
        for topic in xml.topics.values():
            (viewpoint,) = topic.viewpoints.values()
            camera = viewpoint.visualization_info.perspective_camera
            xyz = lambda p: np.array([p.x, p.y, p.z])  # noqa: E731
            assert np.allclose(xyz(camera.camera_view_point), matrix[:3, 3], atol=1e-9)
            assert np.allclose(xyz(camera.camera_direction), matrix[:3, 2], atol=1e-6)
            assert np.allclose(xyz(camera.camera_up_vector), -matrix[:3, 1], atol=1e-6)
            if version == "3.0":
                assert camera.field_of_view == pytest.approx(vertical, abs=1e-5)
                assert camera.aspect_ratio == pytest.approx(intrinsics.width / intrinsics.height)
            else:
                assert camera.field_of_view == pytest.approx(
                    min(max(vertical, FOV_RANGE_21[0]), FOV_RANGE_21[1]), abs=1e-5
                )


def test_the_camera_looks_at_the_element(stud_run, intrinsics):
    # Every planned vertex of a topic's element is in front of the viewpoint camera and
    # inside its field of view, as it was in the capture.
    _, run = stud_run
    view = camera_view(run.registration, intrinsics)
    right = np.cross(view.direction, view.up)
    half = math.radians(view.field_of_view) / 2
    for check in run.all_checks:
        points = np.asarray(check.planned, np.float64) - view.position
        ahead = points @ view.direction
        assert (ahead > 0).all()
        assert (np.abs(points @ view.up) / ahead <= math.tan(half) + 1e-9).all()
        assert (np.abs(points @ right) / ahead <= math.tan(half) * view.aspect_ratio + 1e-9).all()


def test_components_are_coloured_by_verdict(written, stud_run):
    _, path, _ = written
    _, run = stud_run
    verdicts = {c.global_id: c.deviation.verdict for c in run.all_checks}
    with bcf.bcfxml.load(path) as xml:
        for topic in xml.topics.values():
            (viewpoint,) = topic.viewpoints.values()
            coloring = viewpoint.visualization_info.components.coloring
            for color in coloring.color:
                parts = getattr(color, "components", None)
                components = parts.component if parts is not None else color.component
                for component in components:
                    assert color.color == VERDICT_COLORS[verdicts[component.ifc_guid]]


def test_every_viewpoint_has_its_snapshot_under_the_names_bimcollab_reads(written):
    _, path, topics = written
    archive = zipfile.ZipFile(path)
    names = set(archive.namelist())
    with bcf.bcfxml.load(path) as xml:
        assert len(xml.topics) == len(topics)
        for guid, topic in xml.topics.items():
            assert {f"{guid}/{VIEWPOINT_FILE}", f"{guid}/{SNAPSHOT_FILE}"} <= names
            (viewpoint,) = topic.viewpoints.values()
            image = cv2.imdecode(np.frombuffer(viewpoint.snapshot, np.uint8), cv2.IMREAD_COLOR)
            assert image.shape[1] == 640 and image.shape[0] > 100
            # The planned outline (magenta, as in the HTML report) is drawn on it.
            magenta = (image[:, :, 2] > 230) & (image[:, :, 1] < 90) & (image[:, :, 0] > 180)
            assert magenta.sum() > 50


def test_same_run_gives_the_same_topics(stud_run, tmp_path, written):
    version, _, topics = written
    model, run = stud_run
    again = write_bcf(run, tmp_path / "again.bcf", model=model, version=version)
    assert [t.guid for t in again] == [t.guid for t in topics]


def test_header_names_the_ifc_and_its_project(written, stud_run):
    _, path, _ = written
    model, _ = stud_run
    project = model.file.by_type("IfcProject")[0].GlobalId
    with bcf.bcfxml.load(path) as xml:
        for topic in xml.topics.values():
            header = topic.header
            files = header.files.file if hasattr(header, "files") else header.file
            assert [(f.filename, f.ifc_project) for f in files] == [
                ("rectangle_extrusion.ifc", project)
            ]


def test_a_run_that_passes_gives_a_valid_bcf_without_topics(tmp_path):
    model, run = _check("square_ok")
    assert run.passed
    path = tmp_path / "none.bcf"
    assert write_bcf(run, path, model=model) == []
    with bcf.bcfxml.load(path) as xml:
        assert xml.topics == {}
    archive = zipfile.ZipFile(path)
    for name, xsd in (("project.bcfp", "project.xsd"), ("bcf.version", "version.xsd")):
        assert not list(_schema("2.1", xsd).iter_errors(archive.read(name).decode()))


def test_not_measured_elements_get_topics_only_when_asked(stud_run, tmp_path):
    model, run = stud_run
    unseen = dataclasses.replace(
        run.all_checks[1].deviation, matched_vertices=0, coverage=0.0, reason="occluded"
    )
    member = dataclasses.replace(run.elements[0].members[0], deviation=unseen)
    element = dataclasses.replace(run.elements[0], members=(member, *run.elements[0].members[1:]))
    hidden = dataclasses.replace(run, elements=(element,))
    default = write_bcf(hidden, tmp_path / "default.bcf", model=model)
    asked = write_bcf(
        hidden,
        tmp_path / "asked.bcf",
        model=model,
        verdicts=("FAIL", "INCONCLUSIVE", "NOT_MEASURED"),
    )
    assert member.global_id not in {t.global_id for t in default}
    (topic,) = [t for t in asked if t.global_id == member.global_id]
    assert "not measured (occluded)" in topic.title


def test_bad_version_is_refused_in_one_sentence(stud_run, tmp_path):
    model, run = stud_run
    with pytest.raises(FvError, match="BCF version '2.0': expected one of 2.1, 3.0"):
        write_bcf(run, tmp_path / "x.bcf", model=model, version="2.0")
    assert not (tmp_path / "x.bcf").exists()


def test_a_failing_bcf_leaves_none_of_the_check_outputs(stud_run, tmp_path):
    # A run without its camera's intrinsics whose capture has moved: the BCF fails, and the
    # IFC and report written with it in the same run are not left behind.
    model, run = stud_run
    assert run.intrinsics is not None  # a check keeps them: the BCF reads no capture again
    gone = dataclasses.replace(run, capture_path=str(tmp_path / "moved.npz"), intrinsics=None)
    with pytest.raises(FvError):
        write_outputs(
            model,
            gone,
            out=tmp_path / "out.ifc",
            report=tmp_path / "r.json",
            bcf=tmp_path / "r.bcf",
        )
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def _fv(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "fv_bim.cli", *args], capture_output=True, text=True, timeout=300
    )


def _check_args(tmp_path, *extra: str) -> list[str]:
    entry = MANIFEST["rectangle_stud_25mm"]
    return [
        "check",
        str(SAMPLE_MODELS / entry["model"]),
        str(CAPTURES / entry["capture"]),
        "--obs",
        str(CAPTURES / entry["observations"]),
        "--element",
        entry["element"],
        "--tolerance",
        "10mm",
        "--out",
        str(tmp_path / "out.ifc"),
        *extra,
    ]


def test_fv_check_writes_the_bcf_in_the_version_asked(tmp_path):
    result = _fv(*_check_args(tmp_path, "--bcf", str(tmp_path / "r.bcf"), "--bcf-version", "3.0"))
    assert result.returncode == 1, result.stderr  # something is beyond the tolerance
    assert "r.bcf" in result.stdout
    with bcf.bcfxml.load(tmp_path / "r.bcf") as xml:
        assert xml.version.version_id == "3.0" and xml.topics
        header = next(iter(xml.topics.values())).header
        assert header.files.file[0].filename == "out.ifc"  # the IFC with the deviations


def test_fv_check_refuses_a_bcf_over_an_input_and_writes_nothing(tmp_path):
    model = str(SAMPLE_MODELS / MANIFEST["rectangle_stud_25mm"]["model"])
    result = _fv(*_check_args(tmp_path, "--bcf", model))
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1 and "overwrite an input" in result.stderr
    assert "Traceback" not in result.stderr
    assert not (tmp_path / "out.ifc").exists()


def test_fv_check_refuses_an_unknown_bcf_version(tmp_path):
    result = _fv(*_check_args(tmp_path, "--bcf", str(tmp_path / "r.bcf"), "--bcf-version", "2"))
    assert result.returncode == 2 and "--bcf-version" in result.stderr
    assert not list(tmp_path.iterdir())
