"""``fv check`` on real CAD exports: framing elements of ../shared/data/ifc, built slightly wrong.

Run: ``python tests/benchmarks/bench_real_plans.py``. Prints a table (file, element, the true
move, the recovered offset, Hausdorff, coverage, verdict and the verdict the true deviation
deserves) and writes ``real_plans.json`` under ``tests/benchmarks/results/``.

Each case is a capture made with :func:`fv_bim.simulate.simulate` of one element of a real
export: a simulated D455 (848 x 480, three frames) 2–3 m in front of the element's seen face,
five stakes on a wall behind it (on posts 0.2 m in front of the face where the element fills
the view), and one move: the whole frame shifted 8 mm in its plane, one member shifted
45 mm across its length (a stud between two boards it sits on, as a T), or one member turned in its plane. The check runs at 30 mm.
``tests/test_real_plans.py`` runs the same cases (:func:`run_case`) and asserts them.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import warnings
from pathlib import Path

import numpy as np
import shapely

from fv_bim.check import check_capture
from fv_bim.faces import frame_face
from fv_bim.model import open_model
from fv_bim.register import register
from fv_bim.simulate import CameraPose, Move, camera_facing, simulate
from fv_bim.stakes import Observations, observe
from fv_vision.camera import sensor_for_device
from fv_vision.filters import filter_capture

REPO = Path(__file__).resolve().parents[2]
IFC = REPO.parent / "shared" / "data" / "ifc"
TOLERANCE = 0.03
FRAMES = 3

WALL_539 = ("IOSfiles_539--rotated-studs--augmented.ifc", "3JI$iEamr5ahM4reFl2y9O")
FRAME_539 = (
    "IOSfiles_539--rotated-studs--minimal-reproducible--augmented.ifc",
    "34fksRRuT0yfqHeCp02xym",
)
SEMA_602 = ("IOSfiles_602--wall--missing-subtraction--augmented.ifc", "1Qs0f7etL6TOdQXS2Zbj16")
BSI_43 = ("bSI43_wall-elemented-case.ifc", "2ucZRLBGP4uxZW$9i1VAZ8")
#: Two Stendere of the DDS-CAD wall: the short one between a noggin and the top plates, and
#: a full-height one the noggins butt against.
SHORT_STUD_539 = "0NDccWZa9EVOgDZ12RyzXF"
STUD_539 = "3rBJoWCGX2VO$0DijyLJzS"


@dataclasses.dataclass(frozen=True)
class Case:
    """One real-plan case: ``file`` in ../shared/data/ifc, ``element`` checked, the camera
    ``distance`` (metres) and ``yaw`` (degrees) from its seen face, and the move: ``moved``
    (the element or one member), ``shift`` metres along the face's horizontal axis or across
    the member, ``turn`` degrees in the face's plane."""

    name: str
    file: str
    element: str
    distance: float
    yaw: float = 0.0
    moved: str | None = None
    shift: float = 0.0
    turn: float = 0.0
    width: int = 848


CASES = (
    Case("539 wall moved 8 mm", *WALL_539, 2.0, 8.0, shift=0.008),
    Case("539 stud moved 45 mm", *WALL_539, 2.0, 8.0, moved=SHORT_STUD_539, shift=0.045),
    Case("539 stud turned 1°", *WALL_539, 2.0, 8.0, moved=STUD_539, turn=1.0),
    Case("539 minimal frame moved 8 mm", *FRAME_539, 3.0, 0.0, shift=0.008),
    Case("602 SEMA wall moved 8 mm", *SEMA_602, 3.0, 0.0, shift=0.008),
    Case("bSI43 wall moved 8 mm", *BSI_43, 3.0, 0.0, shift=0.008),
)


def stakes_for(model, matrix: np.ndarray, element: str, width: int) -> tuple[dict, float]:
    """Five stakes (name → (3,) metres, project frame) and their disc radius: on a wall
    0.4 m behind the element where the image shows no element, else on posts 0.2 m in front
    of its face, clear of its edges; discs about 14 px across."""
    height = width * 9 // 16
    camera = CameraPose(matrix, width=width, height=height)
    intrinsics, to_camera = camera.intrinsics, camera.to_camera
    face = frame_face(model, element, seen_from=matrix[:3, 3])
    loops = [to_camera[:3, :3] @ loop.T + to_camera[:3, 3:4] for loop in (face.outer, *face.holes)]
    pixels = [intrinsics.project(loop.T) for loop in loops]
    seen = shapely.Polygon(pixels[0], pixels[1:]).buffer(0)
    normal, on_face = to_camera[:3, :3] @ face.normal, loops[0][:, 0]
    behind = float(loops[0][2].max()) + 0.4
    grid = [(0.08, 0.12), (0.92, 0.12), (0.08, 0.88), (0.92, 0.88), (0.5, 0.07), (0.5, 0.93)]
    grid += [(0.05, 0.5), (0.95, 0.5), (0.3, 0.3), (0.7, 0.7), (0.3, 0.7), (0.7, 0.3)]
    stakes = {}
    for index, (fu, fv) in enumerate(grid):
        u, v = fu * width, fv * height
        ray = intrinsics.rays(np.array([u]), np.array([v]))[0]
        pixel = shapely.Point(u, v)
        if not seen.buffer(12).contains(pixel):
            point = ray * behind
        elif seen.buffer(-30).contains(pixel):
            on = ray * float(normal @ on_face) / float(normal @ ray)
            point = on * (1 - 0.2 / np.linalg.norm(on))
        else:
            continue
        stakes[f"S{index + 1}"] = matrix[:3, :3] @ point + matrix[:3, 3]
        if len(stakes) == 5:
            break
    farthest = max(float((to_camera[:3, :3] @ p + to_camera[:3, 3])[2]) for p in stakes.values())
    return stakes, max(0.03, 7.0 * farthest / intrinsics.fx)


def moves_for(model, case: Case) -> list[Move]:
    """The case's move, in the plane of the element's seen face."""
    axes = frame_face(model, case.element).axes
    along = axes[np.argmin(np.abs(axes[:, 2]))]  # the face's horizontal axis
    moved = case.moved or case.element
    moves = []
    if case.turn:
        moves.append(Move(moved, rotate_deg=case.turn))
    if case.shift:
        moves.append(Move(moved, shift=tuple(case.shift * along)))
    return moves


def run_case(case: Case, ifc_dir: Path = IFC):
    """Simulate, register and check one case: (the simulation, the check run)."""
    model = open_model(ifc_dir / case.file)
    matrix = camera_facing(model, case.element, distance=case.distance, yaw_deg=case.yaw)
    stakes, radius = stakes_for(model, matrix, case.element, case.width)
    camera = CameraPose(
        matrix,
        width=case.width,
        height=case.width * 9 // 16,
        frames=FRAMES,
        seed=1,
        stake_radius=radius,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = simulate(model, [case.element], camera, moves=moves_for(model, case), stakes=stakes)
        capture = sim.scene.capture
        depth = filter_capture(capture)
        observed = observe(
            Observations("pixel", dict(sim.observations)),
            depth,
            capture.intrinsics,
            sensor=sensor_for_device(capture.device),
        )
        registration = register(observed, stakes)
        run = check_capture(
            model, capture, registration, elements=[case.element], tolerance=TOLERANCE, depth=depth
        )
    return sim, run


def truth(sim, global_id: str) -> tuple[np.ndarray | None, float]:
    """The true offset ((3,) metres: the mean displacement, as-built minus planned; for an
    element, None unless all its members moved alike) and largest displacement (metres) of
    an element or member of a simulation, from the members' planned and as-built faces."""
    (element,) = sim.truth_json()["elements"]
    whole = global_id == element["global_id"]
    moves = [
        np.vstack(_rings(m["as_built"]["project"])) - np.vstack(_rings(m["planned"]["project"]))
        for m in element["members"]
        if whole or m["global_id"] == global_id
    ]
    worst = float(max(np.linalg.norm(move, axis=1).max() for move in moves))
    every = np.vstack(moves)
    alike = np.ptp(every, axis=0).max() < 1e-9
    return (every.mean(axis=0) if alike or not whole else None), worst


def _rings(loops: dict) -> list[np.ndarray]:
    return [np.asarray(loops["outer"]), *(np.asarray(hole) for hole in loops["holes"])]


def rows(case: Case, sim, run) -> list[dict]:
    """Table rows: the element, and the moved member when one moved."""
    checks = [run.elements[0]]
    if case.moved:
        checks += [m for m in run.elements[0].members if m.global_id == case.moved]
    out = []
    for check in checks:
        offset, worst = truth(sim, check.global_id)
        deviation = check.deviation
        error = None
        if offset is not None and deviation.matched_vertices:
            error = float(np.linalg.norm(deviation.offset - offset))
        out.append(
            {
                "case": case.name,
                "file": case.file,
                "element": f"{check.ifc_class} {check.global_id}"
                + (f" ({check.name})" if check.name else ""),
                "true_offset_mm": None if offset is None else (1000 * offset).round(1).tolist(),
                "true_max_mm": round(1000 * worst, 1),
                "offset_mm": _mm(deviation.offset),
                "offset_error_mm": None if error is None else round(1000 * error, 1),
                "hausdorff_mm": None
                if not deviation.matched_vertices
                else round(1000 * deviation.hausdorff, 1),
                "matched": f"{deviation.matched_vertices}/{deviation.planned_vertices}",
                "coverage": round(deviation.coverage, 2),
                "band_mm": None
                if not np.isfinite(deviation.uncertainty)
                else round(1000 * deviation.uncertainty, 1),
                "verdict": deviation.verdict,
                "reason": deviation.reason if deviation.verdict == "NOT_MEASURED" else None,
                "deserved": "PASS" if worst <= TOLERANCE else "FAIL",
                # The band decides: the tolerance inside it leaves the verdict open, never
                # turned round.
                "consistent": deviation.verdict
                in ("PASS" if worst <= TOLERANCE else "FAIL", "INCONCLUSIVE"),
                "members_failed": sorted(
                    m.name or m.global_id
                    for m in run.elements[0].members
                    if m.deviation.verdict == "FAIL"
                )
                if check is run.elements[0]
                else None,
            }
        )
    return out


def _mm(vector) -> list | None:
    vector = np.asarray(vector, float)
    return None if not np.all(np.isfinite(vector)) else (1000 * vector).round(1).tolist()


def main() -> int:
    if not IFC.is_dir():
        print(f"{IFC} is not present; the real-plan benchmark needs ../shared/data/ifc.")
        return 2
    table = []
    for case in CASES:
        sim, run = run_case(case)
        table += rows(case, sim, run)
    header = f"{'case':32} {'element':52} {'offset err':>10} {'H':>7} {'±95%':>6} {'cov':>5} {'verdict':>13} {'deserved':>8}"
    print(header)
    for row in table:
        error = "-" if row["offset_error_mm"] is None else f"{row['offset_error_mm']:.1f}"
        hausdorff = "-" if row["hausdorff_mm"] is None else f"{row['hausdorff_mm']:.1f}"
        band = "-" if row["band_mm"] is None else f"{row['band_mm']:.1f}"
        print(
            f"{row['case']:32} {row['element'][:52]:52} {error:>10} {hausdorff:>7} {band:>6} "
            f"{row['coverage']:5.2f} {row['verdict']:>13} {row['deserved']:>8}"
        )
    out = REPO / "tests" / "benchmarks" / "results" / "real_plans.json"
    out.write_text(json.dumps({"tolerance_mm": 1000 * TOLERANCE, "rows": table}, indent=1) + "\n")
    print(f"written {out.relative_to(REPO)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
