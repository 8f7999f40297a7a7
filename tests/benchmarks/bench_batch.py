"""Throughput, peak memory and scaling of ``fv batch`` on a simulated day of captures.

Run: ``python tests/benchmarks/bench_batch.py [--captures 50 100 200] [--frames 5]``. Prints
two tables and writes ``batch_speed.json`` and ``batch_fusion.json`` under
``tests/benchmarks/results/``.

The house: ten wall panels (the sample rectangle frame, 1.6 x 0.8 m, two rails and three
studs of 89 mm boards) on the four sides of a 5.6 x 3.8 m rectangle, with stakes on the
floor in front and on posts behind the panels along each side (the model's stake annotations). A capture stands 1.8 m in
front of one panel, walked a little to the side and raised, and sees the panels of that side
it has in view; two of the panels are built wrong (shifted 45 mm, turned 3°; the tolerance is 30 mm). The captures
are simulated once (``fv_bim.simulate``) and checked by :func:`fv_bim.batch.run_batch` with
local processes and with a ``distributed.LocalCluster`` of the same number of workers, each
run from an empty cache, in the same run of this script (speed is a ratio between them, and
the 50 / 100 / 200 times against the first). Peak memory is the largest resident set of the
client plus its workers, sampled every 0.1 s.

Fusion: one panel seen from three poses with independent noise (sensor and stakes' pixels),
``--fusion-runs`` times: the fused uncertainty against one view's, and how often the fused
offset lies within the fused uncertainty of the true shift.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import threading
import time
import warnings
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
RESULTS = REPO / "tests" / "benchmarks" / "results"

#: The house's panels: the sample rectangle frame's boards (frame frame: x along the panel,
#: z up, y into the house; the camera stands on the -y side), 0.2 m apart (a panel whose
#: boards touched its neighbour's would grow into it: one plane).
PANEL_WIDTH = 1.6
PANEL_PITCH = 1.8
#: Per side of the house: its name, its number of panels, where its first panel starts and
#: the direction the side runs (the house is the rectangle [0, 5.6] x [0, 3.8], panels face out).
SIDES = (
    ("S", 3, (0.1, 0.0), 0.0),
    ("E", 2, (5.6, 0.2), 90.0),
    ("N", 3, (5.5, 3.8), 180.0),
    ("W", 2, (0.0, 3.6), 270.0),
)
#: The panels built wrong: (side, index) -> (shift along the side, metres; turn in the face, °).
WRONG = {("S", 1): (0.045, 0.0), ("N", 0): (0.0, 3.0)}
DISTANCE = 1.8
TOLERANCE = "30mm"
#: Stake targets of 6 cm radius: at 424 x 240 the default 3 cm is 2 px at 3 m, and the depth
#: window round a 2 px disc beside a board reads the wall behind (the registration then leaves
#: the stake out, with a warning).
STAKE_RADIUS = 0.06
IMAGE = (424, 240)
FUSION_IMAGE = (640, 360)


def make_house(path: Path) -> dict[str, list[str]]:
    """Write the ten-panel house IFC (IFC4, metres) to ``path``; return side -> panel GUIDs.
    Stakes are named by their side (``S0``, ``S1``, ... ``E0``, ...), 0.45 m apart, so that
    a capture sees six or more."""
    import ifcopenshell
    import ifcopenshell.api.aggregate
    import ifcopenshell.api.context
    import ifcopenshell.api.geometry
    import ifcopenshell.api.root
    import ifcopenshell.api.spatial
    import ifcopenshell.api.unit

    from fv_samples.make_samples import RECTANGLE

    f = ifcopenshell.file(schema="IFC4")
    project = ifcopenshell.api.root.create_entity(f, ifc_class="IfcProject", name="House")
    unit = ifcopenshell.api.unit.add_si_unit(f, unit_type="LENGTHUNIT")
    ifcopenshell.api.unit.assign_unit(f, units=[unit])
    model_context = ifcopenshell.api.context.add_context(f, context_type="Model")
    body = ifcopenshell.api.context.add_context(f, "Model", "Body", "MODEL_VIEW", model_context)
    notes = ifcopenshell.api.context.add_context(
        f, "Model", "Annotation", "MODEL_VIEW", model_context
    )
    storey = ifcopenshell.api.root.create_entity(f, ifc_class="IfcBuildingStorey", name="Ground")
    ifcopenshell.api.aggregate.assign_object(f, products=[storey], relating_object=project)

    def placement(matrix, relative_to=None):
        axes = f.createIfcAxis2Placement3D(
            f.createIfcCartesianPoint(tuple(map(float, matrix[:3, 3]))),
            f.createIfcDirection(tuple(map(float, matrix[:3, 2]))),
            f.createIfcDirection(tuple(map(float, matrix[:3, 0]))),
        )
        return f.createIfcLocalPlacement(relative_to, axes)

    contained, panels = [], {}
    for side, count, start, heading in SIDES:
        turn = _turn(heading)
        along = turn[:3, 0]
        panels[side] = []
        for index in range(count):
            at = turn.copy()
            at[:3, 3] = (*start, 0.0) + along * PANEL_PITCH * index
            panel = ifcopenshell.api.root.create_entity(
                f, ifc_class="IfcElementAssembly", name=f"panel {side}{index + 1}"
            )
            panel.ObjectPlacement = placement(at)
            members = []
            for spec in RECTANGLE.members:
                member = ifcopenshell.api.root.create_entity(
                    f, ifc_class="IfcMember", name=f"{side}{index + 1} {spec.name}"
                )
                member.ObjectPlacement = placement(spec.placement, panel.ObjectPlacement)
                size = spec.profile.max(axis=0) - spec.profile.min(axis=0)
                profile = f.createIfcRectangleProfileDef(
                    "AREA",
                    None,
                    f.createIfcAxis2Placement2D(f.createIfcCartesianPoint((0.0, 0.0)), None),
                    float(size[0]),
                    float(size[1]),
                )
                solid = f.createIfcExtrudedAreaSolid(
                    profile,
                    f.createIfcAxis2Placement3D(f.createIfcCartesianPoint((0.0, 0.0, 0.0))),
                    f.createIfcDirection((0.0, 0.0, 1.0)),
                    float(spec.length),
                )
                shape = f.createIfcShapeRepresentation(body, "Body", "SweptSolid", [solid])
                ifcopenshell.api.geometry.assign_representation(f, member, shape)
                members.append(member)
            ifcopenshell.api.aggregate.assign_object(f, products=members, relating_object=panel)
            contained.append(panel)
            panels[side].append(panel.GlobalId)
        width = PANEL_PITCH * count - (PANEL_PITCH - PANEL_WIDTH)
        for k in range(int(width / 0.45) + 1):  # every 0.45 m: on the floor, on posts behind
            x = 0.45 * k
            local = (x, -0.5, 0.0) if k % 2 == 0 else (x, 0.4, 1.0)
            if x > width:
                continue
            at = np.eye(4)
            at[:3, 3] = (turn @ [*local, 1.0])[:3] + (*start, 0.0)
            stake = ifcopenshell.api.root.create_entity(
                f, ifc_class="IfcAnnotation", name=f"{side}{k}"
            )
            stake.ObjectType = "Stake"
            stake.ObjectPlacement = placement(at)
            point = f.createIfcShapeRepresentation(
                notes, "Annotation", "Point", [f.createIfcCartesianPoint((0.0, 0.0, 0.0))]
            )
            ifcopenshell.api.geometry.assign_representation(f, stake, point)
            contained.append(stake)
    ifcopenshell.api.spatial.assign_container(f, products=contained, relating_structure=storey)
    f.write(str(path))
    return panels


def _turn(heading_deg: float) -> np.ndarray:
    angle = math.radians(heading_deg)
    matrix = np.eye(4)
    matrix[:2, :2] = [[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]]
    return matrix


def simulate_day(
    model_path: Path,
    panels: dict[str, list[str]],
    folder: Path,
    count: int,
    *,
    frames: int = 5,
    seed: int = 0,
) -> Path:
    """Simulate ``count`` captures of the house into ``folder`` and write their manifest
    (``manifest.json``, no ``elements``: each capture checks what it sees). Captures walk
    the panels in turn, from three poses each (left, straight, right), each with its own
    noise seed."""
    from fv_bim.georef import stakes_from_model
    from fv_bim.model import open_model
    from fv_bim.simulate import CameraPose, Move, camera_facing, simulate, write_simulation
    from fv_vision.output import write_json

    model = open_model(model_path)
    stakes = stakes_from_model(model)  # a capture sees its own side's: the house hides the rest
    order = [(side, i, guid) for side, _, _, _ in SIDES for i, guid in enumerate(panels[side])]
    moves = []
    for side, index, guid in order:
        if (side, index) in WRONG:
            shift, turn = WRONG[(side, index)]
            along = _turn(dict((s, h) for s, _, _, h in SIDES)[side])[:3, 0]
            moves.append(Move(guid, shift=tuple(along * shift), rotate_deg=turn))
    entries, truth = [], {}
    for n in range(count):
        side, index, guid = order[n % len(order)]
        yaw = (-12.0, 0.0, 12.0)[(n // len(order)) % 3]
        matrix = camera_facing(model, guid, distance=DISTANCE, yaw_deg=yaw, height_offset=0.3)
        camera = CameraPose(
            matrix,
            width=IMAGE[0],
            height=IMAGE[1],
            frames=frames,
            seed=seed + n,
            noise=True,
            stake_radius=STAKE_RADIUS,
        )
        shown = [g for g in panels[side] if _in_view(model, g, camera)]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # panels partly in view are what a site gives
            seen = simulate(
                model,
                shown,
                camera,
                moves=[m for m in moves if m.element in shown],
                stakes={k: v for k, v in stakes.items() if k.startswith(side)},
            )
        name = f"c{n:03d}_{side}{index + 1}.npz"
        write_simulation(seen, folder / name)
        truth.update(_true_deviations(seen))
        entries.append({"capture": name, "obs": name.replace(".npz", ".obs.csv")})
    manifest = folder / "manifest.json"
    relative = os.path.relpath(Path(model_path).resolve(), folder.resolve())
    # 30 mm: at 424 x 240 from 1.8 m a pixel is 8 mm, so a check's 95 % band is 10-30 mm and
    # a 20 mm tolerance leaves most members INCONCLUSIVE (neither proved in nor out).
    write_json(manifest, {"model": str(relative), "tolerance": TOLERANCE, "captures": entries})
    write_json(folder / "truth.json", truth)
    return manifest


def _true_deviations(seen) -> dict[str, float]:
    """GlobalId -> how far the simulated as-built corners of each element and member lie from
    their planned ones (the largest, metres): the deviation a check should find."""
    found = {}
    for element in seen.elements:
        pairs = [(element.global_id, element.planned_loops, element.as_built_loops)]
        pairs += [(m.global_id, m.loops(m.planned), m.loops(m.as_built)) for m in element.members]
        for guid, planned, built in pairs:
            apart = [
                np.linalg.norm(b - a, axis=1).max() for a, b in zip(planned, built, strict=True)
            ]
            found[guid] = float(max(apart))
    return found


def verdicts_against_truth(result, truth: dict[str, float]) -> dict:
    """Per verdict: how many elements got it and the range of their true deviations (mm)."""
    rows: dict[str, list[float]] = {}
    for element in result.elements:
        rows.setdefault(element.deviation.verdict, []).append(
            1000 * truth.get(element.global_id, 0.0)
        )
    return {
        verdict: {"elements": len(values), "true_mm_min": min(values), "true_mm_max": max(values)}
        for verdict, values in sorted(rows.items())
    }


def _in_view(model, guid: str, camera) -> bool:
    """Whether a corner of the panel's planned face lands 10 px or more inside the image."""
    from fv_bim.faces import frame_face
    from fv_vision.transforms import apply

    corners = apply(camera.to_camera, frame_face(model, guid).outer)
    ahead = corners[corners[:, 2] > 0]
    u, v = camera.intrinsics.project(ahead).T if len(ahead) else (np.zeros(0), np.zeros(0))
    inside = (u >= 10) & (u < camera.width - 10) & (v >= 10) & (v < camera.height - 10)
    return bool(np.any(inside))


class PeakMemory:
    """The largest resident set of this process and its children, bytes, sampled every 0.1 s."""

    def __init__(self) -> None:
        import psutil

        self.process = psutil.Process()
        self.peak = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, daemon=True)

    def __enter__(self) -> PeakMemory:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()

    def _sample(self) -> None:
        import psutil

        while not self._stop.is_set():
            total = 0
            for process in (self.process, *self.process.children(recursive=True)):
                try:
                    total += process.memory_info().rss
                except psutil.Error:
                    continue
            self.peak = max(self.peak, total)
            self._stop.wait(0.1)


def timed_batch(manifest: Path, out: Path, **how) -> dict:
    """One :func:`fv_bim.batch.run_batch` from an empty cache (its own output folder):
    seconds, peak memory, result."""
    from fv_bim.batch import run_batch

    out.parent.mkdir()
    load = os.getloadavg()[0]
    with PeakMemory() as memory:
        start = time.perf_counter()
        result = run_batch(manifest, out=out, progress=False, **how)
        seconds = time.perf_counter() - start
    return {
        "seconds": seconds,
        "peak_mb": memory.peak / 2**20,
        "result": result,
        # The 1-minute load average before and after: other work on the machine shows here.
        "load": (load, os.getloadavg()[0]),
    }


def three_views(
    model_path: Path, panel: str, folder: Path, *, shift, frames: int, seed: int = 0
) -> Path:
    """Three captures of ``panel`` (from the left, the front, the right), built shifted by
    ``shift`` (metres, project frame), each with its own noise; their manifest, naming the
    panel."""
    from fv_bim.georef import stakes_from_model
    from fv_bim.model import open_model
    from fv_bim.simulate import CameraPose, Move, camera_facing, simulate, write_simulation
    from fv_vision.output import write_json

    model = open_model(model_path)
    side = model.by_guid(panel).Name.split()[-1][0]
    stakes = {k: v for k, v in stakes_from_model(model).items() if k.startswith(side)}
    entries = []
    for view, yaw in enumerate((-12.0, 0.0, 12.0)):
        matrix = camera_facing(model, panel, distance=DISTANCE, yaw_deg=yaw, height_offset=0.3)
        camera = CameraPose(
            matrix, width=FUSION_IMAGE[0], height=FUSION_IMAGE[1], frames=frames, seed=seed + view
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            seen = simulate(model, [panel], camera, moves=[Move(panel, shift=shift)], stakes=stakes)
        write_simulation(seen, folder / f"v{view}.npz")
        entries.append({"capture": f"v{view}.npz", "obs": f"v{view}.obs.csv", "elements": [panel]})
    manifest = folder / "manifest.json"
    model_file = os.path.relpath(Path(model_path).resolve(), folder.resolve())
    write_json(manifest, {"model": model_file, "tolerance": "20mm", "captures": entries})
    return manifest


def fusion_runs(model_path: Path, panels: dict, folder: Path, runs: int, frames: int) -> dict:
    """``runs`` times: one panel from three poses, fused; how the band shrinks and covers."""
    from fv_bim.batch import run_batch

    panel = panels["S"][0]
    truth = np.array([0.012, 0.0, 0.0])
    ratios, inside, disagree = [], [], 0
    for run in range(runs):
        where = folder / f"fusion{run}"
        where.mkdir()
        manifest = three_views(model_path, panel, where, shift=truth, frames=frames, seed=10 * run)
        result = run_batch(manifest, out=where / "out.ifc", progress=False, workers=2)
        fused = result.element(panel)
        disagree += fused.disagreement is not None
        singles = [view.uncertainty for view in fused.views]
        ratios.append(fused.deviation.uncertainty / float(np.mean(singles)))
        error = np.linalg.norm(fused.deviation.offset - truth)
        inside.append(bool(error <= fused.deviation.uncertainty))
    return {
        "runs": runs,
        "image": list(FUSION_IMAGE),
        "frames": frames,
        "uncertainty_ratio_mean": float(np.mean(ratios)),
        "expected_ratio": 1 / math.sqrt(3),
        "within_band_share": float(np.mean(inside)),
        "disagreeing_runs": disagree,
    }


def speed_rows(args, house: Path, panels: dict, folder: Path) -> None:
    """The throughput rows: the first N captures of one simulated day, local and on Dask."""
    from fv_vision.output import write_json

    rows = []
    day = folder / "day"
    day.mkdir()
    start = time.perf_counter()
    everything = simulate_day(house, panels, day, max(args.captures), frames=args.frames)
    simulated = time.perf_counter() - start
    truth = json.loads((day / "truth.json").read_text())
    for count in args.captures:  # the first ``count`` captures of the day
        data = json.loads(everything.read_text())
        manifest = day / f"manifest{count}.json"
        write_json(manifest, data | {"captures": data["captures"][:count]})
        local = timed_batch(manifest, day / f"local{count}" / "out.ifc", workers=args.workers)
        dask = timed_batch(
            manifest, day / f"dask{count}" / "out.ifc", scheduler="local", workers=args.workers
        )
        same = _same(local["result"], dask["result"])
        rows.append(
            {
                "captures": count,
                "frames": args.frames,
                "workers": args.workers,
                "simulate_all_s": simulated,
                "local_s": local["seconds"],
                "local_per_min": 60 * count / local["seconds"],
                "local_peak_mb": local["peak_mb"],
                "dask_s": dask["seconds"],
                "dask_per_min": 60 * count / dask["seconds"],
                "dask_peak_mb": dask["peak_mb"],
                "dask_over_local": dask["seconds"] / local["seconds"],
                "local_load_before_after": local["load"],
                "dask_load_before_after": dask["load"],
                "elements": len(local["result"].elements),
                "verdicts": verdicts_against_truth(local["result"], truth),
                "same_results": same,
            }
        )
    base = rows[0]
    for row in rows:
        row["time_over_first"] = row["local_s"] / base["local_s"]
        row["captures_over_first"] = row["captures"] / base["captures"]
    print(
        f"{'captures':>8} {'local s':>8} {'/min':>6} {'peak MB':>8} {'dask s':>7} {'/min':>6} "
        f"{'peak MB':>8} {'dask/local':>10} {'t/t0':>5} {'n/n0':>5} same"
    )
    for r in rows:
        print(
            f"{r['captures']:>8} {r['local_s']:>8.1f} {r['local_per_min']:>6.1f} "
            f"{r['local_peak_mb']:>8.0f} {r['dask_s']:>7.1f} {r['dask_per_min']:>6.1f} "
            f"{r['dask_peak_mb']:>8.0f} {r['dask_over_local']:>10.2f} "
            f"{r['time_over_first']:>5.2f} {r['captures_over_first']:>5.1f} {r['same_results']}"
        )
    print(f"\nverdicts at {TOLERANCE} (true deviation of the elements that got each, mm):")
    for r in rows:
        got = ", ".join(
            f"{verdict} {v['elements']} ({v['true_mm_min']:.0f}-{v['true_mm_max']:.0f})"
            for verdict, v in r["verdicts"].items()
        )
        print(f"{r['captures']:>8} captures: {got}")
    write_json(RESULTS / "batch_speed.json", {"machine_cores": _cores(), "rows": rows})


def main(argv: list[str] | None = None) -> int:
    from fv_vision.output import write_json

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--captures", type=int, nargs="+", default=[50, 100, 200])
    parser.add_argument("--frames", type=int, default=5)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--fusion-runs", type=int, default=20)
    parser.add_argument(
        "--fusion-only", action="store_true", help="only the fusion runs (batch_fusion.json)"
    )
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="fv-bench-batch-") as tmp:
        folder = Path(tmp)
        house = folder / "house.ifc"
        panels = make_house(house)
        if not args.fusion_only:
            speed_rows(args, house, panels, folder)
        fusion = {}
        if args.fusion_runs:
            fusion = fusion_runs(house, panels, folder, args.fusion_runs, args.frames)
            print(
                f"fusion of 3 views, {fusion['runs']} runs: uncertainty ratio "
                f"{fusion['uncertainty_ratio_mean']:.3f} (1/sqrt(3) = {fusion['expected_ratio']:.3f}), "
                f"fused offset within its band of the truth in {100 * fusion['within_band_share']:.0f}%"
            )
            write_json(RESULTS / "batch_fusion.json", fusion)
    return 0


def _same(a, b) -> bool:
    """Whether two batch results give every element the same verdict and figures (to 1 µm)."""
    if [e.global_id for e in a.elements] != [e.global_id for e in b.elements]:
        return False
    for x, y in zip(a.elements, b.elements, strict=True):
        if x.deviation.verdict != y.deviation.verdict:
            return False
        if not np.allclose(x.deviation.offset, y.deviation.offset, atol=1e-6, equal_nan=True):
            return False
    return True


def _cores() -> int:
    return len(os.sched_getaffinity(0))


if __name__ == "__main__":
    sys.exit(main())
