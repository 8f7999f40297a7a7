"""``fv check`` on framing elements of real CAD exports (../shared/data/ifc), built slightly
wrong in a simulated capture: each gets the verdict its true deviation deserves, with the
offset within 5 mm; an element seen too little gets NOT_MEASURED with the reason.

The cases and how they are posed are the real-plan benchmark's
(``tests/benchmarks/bench_real_plans.py``), run once per module.
"""

from __future__ import annotations

import numpy as np
import pytest
from benchmarks.bench_real_plans import CASES, SHORT_STUD_539, rows, run_case
from conftest import shared_data

from fv_bim.match import match_gate

BY_NAME = {case.name: case for case in CASES}


@pytest.fixture(scope="module")
def results():
    ifc_dir = shared_data("ifc")
    cache = {}

    def get(name: str):
        if name not in cache:
            case = BY_NAME[name]
            sim, run = run_case(case, ifc_dir)
            cache[name] = (case, sim, run, rows(case, sim, run))
        return cache[name]

    return get


@pytest.mark.parametrize(
    "name",
    [
        "539 wall moved 8 mm",
        "539 stud moved 45 mm",
        "539 stud turned 1°",
        "539 minimal frame moved 8 mm",
        "bSI43 wall moved 8 mm",
    ],
)
def test_each_framing_element_gets_the_verdict_its_true_deviation_deserves(name, results):
    *_, table = results(name)
    for row in table:
        # Stakes picked by hand (1 px) at 3 m leave a band of about ±20 mm: an 8 mm move
        # against 30 mm can be INCONCLUSIVE, never FAIL; and the band covers the truth.
        assert row["consistent"], row
        if row["verdict"] == "INCONCLUSIVE":
            assert abs(row["hausdorff_mm"] - row["true_max_mm"]) <= row["band_mm"], row
        if row["offset_error_mm"] is not None:
            assert row["offset_error_mm"] <= 5.0, row


def test_a_dds_cad_wall_moved_8mm_passes_members_included(results):
    _, _, run, table = results("539 wall moved 8 mm")
    wall = run.elements[0]
    assert wall.deviation.verdict == "PASS" and wall.deviation.coverage > 0.9
    verdicts = {m.global_id: m.deviation.verdict for m in wall.members}
    assert len(verdicts) == 9 and "FAIL" not in verdicts.values()
    studs_and_noggins = [m for m in wall.members if m.name in ("Stendere", "Losholt")]
    assert all(m.deviation.verdict == "PASS" for m in studs_and_noggins)


def test_the_moved_stud_is_the_one_member_that_fails(results):
    _, _, run, _ = results("539 stud moved 45 mm")
    failing = [m.global_id for m in run.elements[0].members if m.deviation.verdict == "FAIL"]
    assert failing == [SHORT_STUD_539]


def test_a_wall_wider_than_the_view_is_not_measured_and_no_far_pair_is_accepted(results):
    _, _, run, table = results("602 SEMA wall moved 8 mm")
    (member,) = run.elements
    deviation = member.deviation
    assert deviation.verdict == "NOT_MEASURED" and deviation.reason == "out of view"
    assert deviation.coverage < 0.5
    # 16 planned vertices, near-duplicates 1 mm and 13 mm apart merged (as the sensor sees them)
    assert deviation.planned_vertices < 16
    gaps = np.linalg.norm(member.measured - member.planned, axis=1)
    assert gaps.max() <= match_gate(0.03, run.registration.rms)
    assert table[0]["offset_error_mm"] <= 5.0


def test_an_ifc4x3_wall_is_checked_on_the_sheet_the_camera_sees(results):
    _, _, run, _ = results("bSI43 wall moved 8 mm")
    wall = run.elements[0]
    assert wall.deviation.verdict in ("PASS", "INCONCLUSIVE") and wall.deviation.coverage > 0.9
    members = {m.name: m.deviation for m in wall.members}
    assert members["Panel Reverse"].verdict in ("PASS", "INCONCLUSIVE")
    for hidden in ("Track", "Studs", "Panel Forward"):  # behind the sheet
        assert members[hidden].verdict == "NOT_MEASURED"
        assert members[hidden].reason in ("occluded", "not found")
