"""Where does the plan-guided refit put an edge, against where it was built? Simulated checks.

Run: ``python tests/benchmarks/bench_edges.py [--runs 6]``. Prints a table and writes
``edges.json`` under ``tests/benchmarks/results/``.

Each run is ``bench_targets.simulated_check``'s recipe (the sample rectangle frame,
``rectangle_extrusion.ifc``, seen by a simulated D455 from 1.5–2.5 m, turned up to 15°, 30
frames, registered from the stakes' simulated observations, checked as ``fv check`` does) with
the centre stud built 0, 10 or 25 mm off its layout across the frame. Every edge the guided
measurement fitted (``fv_bim.guided.measure_face``, its image line) is compared with the
simulator's true as-built edge in the camera frame (the simulator's camera is exact, so the
registration's error is out): the fitted line is lifted onto the true face's plane at the
true edge's middle and its signed distance across the true edge is the error, positive
outward (off the measured region: the region measured too big). For the edges the move
shifted, the error toward the planned position is given too (positive: pulled toward plan).
The unmoved edges are split by the board's side face at the edge: seen (wider than half a
pixel beyond the edge in the image, where the region's growth can creep onto it) or hidden.
Run ``--label before`` on the old code and ``--label after`` on the new: both are kept.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

import bench_targets  # noqa: E402

from fv_bim.simulate import Move  # noqa: E402
from fv_vision.geometry import newell_normal  # noqa: E402

SHIFTS_MM = (0.0, 10.0, 25.0)
MOVED = 0.005  # metres: an edge the move shifted by more than this is a moved edge
DEPTH_M = 0.038  # the sample's boards, front to back
SIDE_SEEN_PX = 0.5  # a side face wider than this (pixels) beyond its edge is seen


_MOVES_25MM = bench_targets.moves_for


def _moves(model, shift_mm: float) -> list[Move]:
    moves = _MOVES_25MM(model, bench_targets.CASES[0])
    if shift_mm == 0.0:
        return []
    return [Move(m.element, shift=tuple(np.asarray(m.shift) * shift_mm / 25.0)) for m in moves]


def _run(model, shift_mm: float, seed: int, folder: Path):
    """(guided faces measured, intrinsics, truth) of one simulated check."""
    import fv_bim.check as check

    captured = []
    measure = check.measure_face

    def recording(region, loops, **options):
        face = measure(region, loops, **options)
        captured.append((face, options["intrinsics"]))
        return face

    original = bench_targets.moves_for
    bench_targets.moves_for = lambda model, case: _moves(model, shift_mm)
    check.measure_face = recording
    try:
        _, truth = bench_targets.simulated_check(model, bench_targets.CASES[0], seed, folder)
    finally:
        check.measure_face = measure
        bench_targets.moves_for = original
    return captured, truth


def _edges(loops: dict) -> list[tuple[np.ndarray, bool, np.ndarray]]:
    """Every edge of a truth face, outer loop then holes: ((2, 3) metres, whether it is a
    hole's, (3,) its loop's centroid)."""
    out = []
    for k, loop in enumerate([loops["outer"], *loops["holes"]]):
        loop = np.asarray(loop, float)
        out += [
            (loop[[i, (i + 1) % len(loop)]], k > 0, loop.mean(axis=0)) for i in range(len(loop))
        ]
    return out


def _true_edge(planned: np.ndarray, built: list) -> tuple:
    """The as-built edge (camera frame) of a planned one: parallel, nearest across and along."""
    a, b = planned
    along = (b - a) / np.linalg.norm(b - a)
    best, score = None, np.inf
    for edge in built:
        c, d = edge[0]
        if abs(float((d - c) @ along)) < 0.99 * np.linalg.norm(d - c):
            continue
        offset = 0.5 * (c + d) - 0.5 * (a + b)
        across = np.linalg.norm(offset - (offset @ along) * along)
        value = across + 0.1 * abs(float(offset @ along))
        if value < score:
            best, score = edge, value
    return best


def edge_errors(face, intrinsics, truth_element: dict) -> list[dict]:
    """Per fitted edge: its signed error across the true edge (metres, positive outward) and,
    when the move shifted it, toward the plan."""
    planned_project = [e[0] for e in _edges(truth_element["planned"]["project"])]
    planned_camera = [e[0] for e in _edges(truth_element["planned"]["camera"])]
    built = _edges(truth_element["as_built"]["camera"])
    outer = np.asarray(truth_element["as_built"]["camera"]["outer"], float)
    normal = newell_normal(outer - outer.mean(axis=0))
    normal = normal / np.linalg.norm(normal)
    rows = []
    for edge in face.edges:
        if not edge.measured:
            continue
        loop = face.planned_loops[edge.loop]
        mid = 0.5 * (loop[edge.start] + loop[(edge.start + 1) % len(loop)])
        index = int(np.argmin([np.linalg.norm(e.mean(axis=0) - mid) for e in planned_project]))
        (a, b), hole, inside = _true_edge(planned_camera[index], built)
        middle = 0.5 * (a + b)
        along = (b - a) / np.linalg.norm(b - a)
        across = np.cross(normal, along)
        away = (middle - inside) if not hole else (inside - middle)  # off the region
        across = across if across @ away > 0 else -across
        # The fitted image line, lifted onto the true plane: the point of it across the middle.
        point, direction = edge.line
        ts = np.linspace(-300.0, 300.0, 601)
        pixels = point + ts[:, None] * direction
        rays = intrinsics.rays(pixels[:, 0], pixels[:, 1])
        lifted = rays * ((middle @ normal) / (rays @ normal))[:, None]
        s = (lifted - middle) @ along
        order = np.argsort(s)
        hit_t = float(np.interp(0.0, s[order], ts[order]))
        on_line = point + hit_t * direction
        ray = intrinsics.rays(np.array([on_line[0]]), np.array([on_line[1]]))[0]
        hit = ray * (middle @ normal) / (ray @ normal)
        error = float((hit - middle) @ across)
        shift = float((planned_camera[index].mean(axis=0) - middle) @ across)
        # The board's side face at this edge, as deep as the member, away from the camera:
        # its width in the image beyond the edge, pixels (positive: seen, negative: hidden).
        back = normal if normal @ middle > 0 else -normal
        ends = intrinsics.project(np.array([middle, middle + DEPTH_M * back]))
        image_across = intrinsics.project(np.array([middle + 0.01 * across]))[0] - ends[0]
        image_across = image_across / np.linalg.norm(image_across)
        side_px = float((ends[1] - ends[0]) @ image_across)
        rows.append(
            {
                "loop": "hole" if hole else "outer",
                "moved_m": shift,
                "error_m": error,
                "toward_plan_m": error * np.sign(shift) if abs(shift) > MOVED else None,
                "distance_m": float(np.linalg.norm(middle)),
                "pixels": edge.pixels,
                "side_px": side_px,
            }
        )
    return rows


def _stats(values) -> dict:
    values = np.asarray([v for v in values if v is not None], float)
    if not len(values):
        return {"n": 0}
    return {
        "n": int(len(values)),
        "mean_mm": 1000 * float(values.mean()),
        "sd_mm": 1000 * float(values.std(ddof=1)) if len(values) > 1 else 0.0,
        "p95_abs_mm": 1000 * float(np.percentile(np.abs(values), 95)),
        "max_abs_mm": 1000 * float(np.abs(values).max()),
    }


def main(argv: list[str] | None = None) -> int:
    from fv_bim.model import open_model
    from fv_vision.output import write_json

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=6, help="simulated checks per shift")
    parser.add_argument("--label", default="after", help="the key the figures go under")
    args = parser.parse_args(argv)
    model = open_model(bench_targets.MODEL)
    results = {}
    with tempfile.TemporaryDirectory() as folder:
        for shift in SHIFTS_MM:
            rows = []
            for seed in range(args.runs):
                captured, truth = _run(model, shift, seed, Path(folder))
                element = truth["elements"][0]
                for face, intrinsics in captured:
                    rows += edge_errors(face, intrinsics, element)
            moved = [r for r in rows if r["toward_plan_m"] is not None]
            still = [r for r in rows if r["toward_plan_m"] is None]
            results[f"{shift:.0f} mm"] = {
                "unmoved, outward": _stats(r["error_m"] for r in still),
                "unmoved outer, outward": _stats(
                    r["error_m"] for r in still if r["loop"] == "outer"
                ),
                "unmoved hole, outward": _stats(r["error_m"] for r in still if r["loop"] == "hole"),
                "unmoved, side face seen": _stats(
                    r["error_m"] for r in still if r["side_px"] > SIDE_SEEN_PX
                ),
                "unmoved, side face hidden": _stats(
                    r["error_m"] for r in still if r["side_px"] < -SIDE_SEEN_PX
                ),
                "moved, outward": _stats(r["error_m"] for r in moved),
                "moved, toward plan": _stats(r["toward_plan_m"] for r in moved),
            }
    print(f"guided edge error across the true edge, {args.runs} simulated checks per shift (mm)")
    print(f"{'shift':<6} {'edges':<26} {'n':>4} {'mean':>6} {'sd':>5} {'p95|e|':>6} {'max|e|':>6}")
    for shift, parts in results.items():
        for part, s in parts.items():
            if s["n"]:
                print(
                    f"{shift:<6} {part:<26} {s['n']:>4} {s['mean_mm']:6.2f} {s['sd_mm']:5.2f} "
                    f"{s['p95_abs_mm']:6.2f} {s['max_abs_mm']:6.2f}"
                )
    out = Path(__file__).parent / "results" / "edges.json"
    previous = {}
    if out.exists():
        import json

        previous = json.loads(out.read_text())
    previous[args.label] = {"runs": args.runs} | results
    write_json(out, previous)
    print(f"wrote {out.relative_to(bench_targets.REPO)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
