"""Speed of ``fv points``: the real DDS-CAD frame, a generated 20,000-member model, whole
files against IfcOpenShell's geometry iterator, and the traces beside the iterator on the
same elements.

Run: ``python tests/benchmarks/bench_points.py [--members 20000] [--clipped-members 2600]
[--repeats 3] [--extra MORE.ifc ...] [--out tests/benchmarks/results]``. Prints the tables
and writes ``points.json``.

Figures are the best of ``--repeats`` wall-clock runs on this machine (other processes share
its cores, so the best run is the least disturbed one):

- ``539``: open the DDS-CAD file (``../shared/data/ifc/IOSfiles_539--rotated-studs--augmented.ifc``)
  and get the points of all its elements (425 members and beams, 56 of them clipped, traced
  through their clips). Target: under 2 s.
- ``generated``: the same for a generated model of ``--members`` extruded members (written
  entity by entity into a temporary folder; the writing is not timed). Target: under 5 s.
- ``whole files``: ``fv points MODEL --json OUT`` (open, trace, write) against opening the
  file with IfcOpenShell and running its geometry iterator on all cores over the same
  elements, vertices into numpy; the ratio is geom time / fv time (target: at least 4), and
  each way's peak resident memory, measured in a fresh process, and how far apart the two
  ways put the traced elements' vertices. On the 539 frame, on a
  generated model of ``--clipped-members`` members a third of them clipped as Tekla and
  DDS-CAD clip (sloped stud tops, mitred plates), and on any ``--extra`` files.
- ``traces vs geom``: ``trace_model`` and ``ifcopenshell.geom.iterator`` (world coordinates,
  vertices into numpy) on the same traceable elements; the ratio is geom time / trace time.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import ifcopenshell
import ifcopenshell.geom
import numpy as np

from fv_bim.dread import geom_settings, trace_model
from fv_bim.model import open_model
from fv_vision.output import write_json

REPO = Path(__file__).resolve().parents[2]
SHARED_IFC = REPO.parent / "shared" / "data" / "ifc"
DDS_CAD = SHARED_IFC / "IOSfiles_539--rotated-studs--augmented.ifc"
LIMITS = {"539": 2.0, "generated": 5.0}


def best_of(repeats: int, run) -> tuple[float, object]:
    best, result = float("inf"), None
    for _ in range(repeats):
        started = time.perf_counter()
        result = run()
        best = min(best, time.perf_counter() - started)
    return best, result


def open_and_trace(path: Path):
    model = open_model(path)
    return trace_model(model)


def geom_iterate(ifc, elements, threads: int) -> dict[int, np.ndarray]:
    """IfcOpenShell's geometry iterator over ``elements`` of the opened file ``ifc`` on
    ``threads`` threads: world-coordinate vertices (K, 3) metres by element step id."""
    iterator = ifcopenshell.geom.iterator(geom_settings(), ifc, threads, include=elements)
    vertices = {}
    if iterator.initialize():
        while True:
            shape = iterator.get()
            vertices[shape.id] = np.asarray(shape.geometry.verts, dtype=float).reshape(-1, 3)
            if not iterator.next():
                break
    return vertices


def write_generated_model(path: Path, members: int, *, clipped: bool = False) -> None:
    """A millimetre IFC4 model of ``members`` extruded 38x89 / 38x140 boards in 20-member walls.

    Studs stand (extruded along z), plates lie (extruded along x); every member has its own
    placement relative to its wall, its own extrusion, and one of two shared profiles.
    With ``clipped``, a third of the members are cut as a Tekla or DDS-CAD export cuts them:
    studs get a sloped top (one ``IfcBooleanClippingResult`` with an ``IfcHalfSpaceSolid``),
    plates a mitre at each end (a clip of a clip), each with its own half-space and plane.
    """
    f = ifcopenshell.file(schema="IFC4")
    unit = f.createIfcSIUnit(None, "LENGTHUNIT", "MILLI", "METRE")
    origin = f.createIfcCartesianPoint((0.0, 0.0, 0.0))
    world = f.createIfcAxis2Placement3D(origin, None, None)
    context = f.createIfcGeometricRepresentationContext(None, "Model", 3, 1e-5, world, None)
    body = f.createIfcGeometricRepresentationSubContext(
        "Body", "Model", None, None, None, None, context, None, "MODEL_VIEW", None
    )
    project = f.createIfcProject(
        ifcopenshell.guid.new(),
        Name="generated",
        UnitsInContext=f.createIfcUnitAssignment([unit]),
        RepresentationContexts=[context],
    )
    site_placement = f.createIfcLocalPlacement(None, world)
    site = f.createIfcSite(ifcopenshell.guid.new(), Name="site", ObjectPlacement=site_placement)
    f.createIfcRelAggregates(ifcopenshell.guid.new(), RelatingObject=project, RelatedObjects=[site])
    profiles = [
        f.createIfcRectangleProfileDef("AREA", None, None, 38.0, 89.0),
        f.createIfcRectangleProfileDef("AREA", None, None, 38.0, 140.0),
    ]
    up = f.createIfcDirection((0.0, 0.0, 1.0))
    along_x = f.createIfcDirection((1.0, 0.0, 0.0))
    lying = f.createIfcAxis2Placement3D(origin, along_x, f.createIfcDirection((0.0, 1.0, 0.0)))
    standing = f.createIfcAxis2Placement3D(origin, None, None)
    elements = []
    wall_placement = None
    for i in range(members):
        wall, slot = divmod(i, 20)
        if slot == 0:
            where = f.createIfcCartesianPoint((0.0, 3000.0 * wall, 0.0))
            wall_placement = f.createIfcLocalPlacement(
                site_placement, f.createIfcAxis2Placement3D(where, None, None)
            )
        plate = slot < 2
        xyz = (0.0, 0.0, 2362.0 * slot) if plate else (400.0 * (slot - 2), 0.0, 38.0)
        placement = f.createIfcLocalPlacement(
            wall_placement, f.createIfcAxis2Placement3D(f.createIfcCartesianPoint(xyz), None, None)
        )
        length = 7200.0 if plate else 2324.0 + (i % 7)
        solid = f.createIfcExtrudedAreaSolid(
            profiles[i % 2], lying if plate else standing, up, length
        )
        kind = "SweptSolid"
        if clipped and i % 3 == 0:
            solid, kind = _clip_member(f, solid, plate, length), "Clipping"
        shape = f.createIfcProductDefinitionShape(
            None, None, [f.createIfcShapeRepresentation(body, "Body", kind, [solid])]
        )
        elements.append(
            f.createIfcMember(
                ifcopenshell.guid.new(),
                Name="plate" if plate else "stud",
                ObjectPlacement=placement,
                Representation=shape,
                PredefinedType="PLATE" if plate else "STUD",
            )
        )
    f.createIfcRelContainedInSpatialStructure(
        ifcopenshell.guid.new(), RelatedElements=elements, RelatingStructure=site
    )
    f.write(str(path))


def _clip_member(f, solid, plate: bool, length: float):
    """``solid`` cut: a plate (lying along x) mitred at both ends, a stud's top sloped 10°."""

    def half_space(xyz, normal):
        point = f.createIfcCartesianPoint(tuple(map(float, xyz)))
        plane = f.createIfcPlane(
            f.createIfcAxis2Placement3D(point, f.createIfcDirection(normal), None)
        )
        return f.createIfcHalfSpaceSolid(plane, False)

    if plate:
        start = half_space((40.0, 0.0, 0.0), (-1.0, 0.0, 0.6))
        end = half_space((length - 40.0, 0.0, 0.0), (1.0, 0.0, 0.6))
        first = f.createIfcBooleanClippingResult("DIFFERENCE", solid, start)
        return f.createIfcBooleanClippingResult("DIFFERENCE", first, end)
    top = half_space((0.0, 0.0, length - 30.0), (0.0, 0.17, 1.0))
    return f.createIfcBooleanClippingResult("DIFFERENCE", solid, top)


def compare(label: str, model, elements, repeats: int) -> dict:
    trace_s, (traced, _) = best_of(repeats, lambda: trace_model(model, elements=elements))
    geom_1, _ = best_of(repeats, lambda: geom_iterate(model.file, elements, 1))
    threads = os.cpu_count() or 1
    geom_n, _ = best_of(repeats, lambda: geom_iterate(model.file, elements, threads))
    return {
        "case": label,
        "elements": len(elements),
        "sources": sorted({e.source for e in traced}),
        "trace_s": trace_s,
        "geom_1_thread_s": geom_1,
        f"geom_{threads}_threads_s": geom_n,
        "ratio_1_thread": geom_1 / trace_s,
        "ratio_all_threads": geom_n / trace_s,
    }


def fv_points_json(path: Path, out: Path) -> None:
    """What ``fv points MODEL --json OUT`` does: open, trace every element, write the JSON."""
    from fv_bim.cli import main as fv

    with contextlib.redirect_stdout(io.StringIO()):
        assert fv(["points", str(path), "--json", str(out)]) == 0
    out.unlink()


def geom_all(path: Path, threads: int) -> dict[int, np.ndarray]:
    """IfcOpenShell's way to the same points: open, iterate the elements ``fv points`` takes
    by default (every IfcElement but openings)."""
    ifc = ifcopenshell.open(str(path))
    elements = [e for e in ifc.by_type("IfcElement") if not e.is_a("IfcFeatureElementSubtraction")]
    return geom_iterate(ifc, elements, threads)


def peak_mb(way: str, path: Path) -> float:
    """The peak resident memory (MB) of one run of ``way`` (``fv`` or ``geom``) on ``path``,
    in a fresh Python process (its interpreter and imports included: about 110 MB for
    ``fv``, which imports FrameVision's modules, numpy and IfcOpenShell)."""
    done = subprocess.run(
        [sys.executable, __file__, "--peak-of", way, str(path)],
        capture_output=True,
        text=True,
        check=True,
    )
    return float(done.stdout.strip().splitlines()[-1])


def _run_for_peak(way: str, path: Path) -> None:
    with tempfile.TemporaryDirectory(prefix="fv-bench-") as folder:
        if way == "fv":
            fv_points_json(path, Path(folder) / "points.json")
        else:
            geom_all(path, os.cpu_count() or 1)
    # VmHWM, this process's own high-water mark: getrusage's ru_maxrss carries the parent's
    # peak across exec on Linux.
    status = Path("/proc/self/status").read_text()
    peak_kb = next(int(line.split()[1]) for line in status.splitlines() if line.startswith("VmHWM"))
    print(peak_kb / 1024)


def whole_file(label: str, path: Path, repeats: int) -> dict:
    """``fv points --json`` against the geometry iterator on a whole file, memory included."""
    threads = os.cpu_count() or 1
    with tempfile.TemporaryDirectory(prefix="fv-bench-") as folder:
        out = Path(folder) / "points.json"
        fv_s, _ = best_of(repeats, lambda: fv_points_json(path, out))
    from scipy.spatial import cKDTree  # here: the peak-memory runs import this module

    geom_s, vertices = best_of(repeats, lambda: geom_all(path, threads))
    model = open_model(path)
    traced, _ = trace_model(model)
    # How far apart the two ways put the traced elements' vertices (each way's to the other's).
    apart = [
        max(cKDTree(geom).query(e.points)[0].max(), cKDTree(e.points).query(geom)[0].max())
        for e in traced
        if e.source != "geom" and len(geom := vertices.get(model.by_guid(e.global_id).id(), ()))
    ]
    return {
        "case": label,
        "file": path.name,
        "elements": len(vertices),
        "clipped": sum(e.clipped for e in traced),
        "clipped_traced": sum(e.clipped and e.source != "geom" for e in traced),
        "geom_elements": sum(e.source == "geom" for e in traced),
        "traced_vs_geom_max_m": max(apart, default=0.0),
        "fv_points_json_s": fv_s,
        f"geom_{threads}_threads_s": geom_s,
        "ratio": geom_s / fv_s,
        "fv_peak_mb": peak_mb("fv", path),
        "geom_peak_mb": peak_mb("geom", path),
    }


def traceable(model) -> list:
    traced, _ = trace_model(model)
    return [model.by_guid(e.global_id) for e in traced if e.source != "geom"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--members", type=int, default=20000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=REPO / "tests" / "benchmarks" / "results")
    parser.add_argument(
        "--clipped-members", type=int, default=2600, help="members of the generated clipped model"
    )
    parser.add_argument(
        "--extra",
        type=Path,
        nargs="*",
        default=[],
        help="more IFC files to time whole (fv points --json against the geometry iterator)",
    )
    parser.add_argument("--peak-of", nargs=2, metavar=("WAY", "PATH"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.peak_of:
        _run_for_peak(args.peak_of[0], Path(args.peak_of[1]))
        return 0
    if not DDS_CAD.exists():
        print(f"{DDS_CAD} is not present (../shared/data beside the repository).", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    results: dict = {
        "machine": {
            "python": platform.python_version(),
            "ifcopenshell": ifcopenshell.version,
            "cpus": os.cpu_count(),
            "platform": platform.platform(),
        },
        "repeats": args.repeats,
    }

    dds_s, (traced, skipped) = best_of(args.repeats, lambda: open_and_trace(DDS_CAD))
    results["539"] = {
        "file": DDS_CAD.name,
        "elements": len(traced),
        "skipped": len(skipped),
        "seconds": dds_s,
        "limit_s": LIMITS["539"],
    }

    with tempfile.TemporaryDirectory(prefix="fv-bench-") as folder:
        path = Path(folder) / "generated.ifc"
        started = time.perf_counter()
        write_generated_model(path, args.members)
        written_s = time.perf_counter() - started
        gen_s, (traced, skipped) = best_of(args.repeats, lambda: open_and_trace(path))
        points = sum(len(e.points) for e in traced)
        results["generated"] = {
            "members": args.members,
            "elements": len(traced),
            "points": points,
            "write_s": written_s,
            "seconds": gen_s,
            "limit_s": LIMITS["generated"],
            "fv_points_json_peak_mb": peak_mb("fv", path),
            "geom_peak_mb": peak_mb("geom", path),
        }
        model = open_model(path)
        subset = model.file.by_type("IfcMember")[:2000]
        comparisons = [compare("generated, 2000 extruded members", model, subset, args.repeats)]
        clipped = Path(folder) / "generated_clipped.ifc"
        write_generated_model(clipped, args.clipped_members, clipped=True)
        files = [
            whole_file("539 DDS-CAD frame (56 clipped)", DDS_CAD, args.repeats),
            whole_file(
                f"generated, {args.clipped_members} members, a third clipped",
                clipped,
                args.repeats,
            ),
        ]
        files += [whole_file(extra.name, extra, args.repeats) for extra in args.extra]
    results["whole_files"] = files

    dds = open_model(DDS_CAD)
    comparisons.append(
        compare("539 DDS-CAD, all members (56 clipped)", dds, traceable(dds), args.repeats)
    )
    for name, label in [
        ("IOSfiles_487.ifc", "487 ArchiCAD, Brep windows and doors"),
        ("IOSfiles_TestModel_IFC4Add2.ifc", "Revit TestModel, mapped/extrusion/tessellation"),
    ]:
        model = open_model(SHARED_IFC / name)
        comparisons.append(compare(label, model, traceable(model), args.repeats))
    results["traces_vs_geom"] = comparisons

    print(f"{'case':<48} {'elements':>8} {'seconds':>8} {'limit':>6}  verdict")
    for key, label in (
        ("539", "539 DDS-CAD frame, open + all elements"),
        ("generated", f"generated {args.members} members, open + all"),
    ):
        row = results[key]
        verdict = "ok" if row["seconds"] <= row["limit_s"] else "TOO SLOW"
        print(
            f"{label:<48} {row['elements']:>8} {row['seconds']:>8.2f} "
            f"{row['limit_s']:>6.0f}  {verdict}"
        )
    print()
    print(
        f"{'traces vs ifcopenshell.geom':<48} {'elements':>8} {'trace s':>8} {'geom 1t':>8} "
        f"{'ratio':>6} {'geom Nt':>8} {'ratio':>6}"
    )
    for row in comparisons:
        geom_n = next(
            v for k, v in row.items() if k.startswith("geom_") and k.endswith("threads_s")
        )
        print(
            f"{row['case']:<48} {row['elements']:>8} {row['trace_s']:>8.3f} "
            f"{row['geom_1_thread_s']:>8.3f} "
            f"{row['ratio_1_thread']:>6.1f} {geom_n:>8.3f} {row['ratio_all_threads']:>6.1f}"
        )
    print()
    print(
        f"{'fv points --json vs geometry iterator, whole files':<48} {'elements':>8} "
        f"{'clipped':>7} {'fv s':>7} {'geom s':>7} {'ratio':>6} {'fv MB':>6} {'geom MB':>7} "
        f"{'apart m':>9}"
    )
    for row in files:
        geom_s = next(v for k, v in row.items() if k.startswith("geom_") and k.endswith("_s"))
        print(
            f"{row['case']:<48} {row['elements']:>8} {row['clipped']:>7} "
            f"{row['fv_points_json_s']:>7.3f} {geom_s:>7.3f} {row['ratio']:>6.1f} "
            f"{row['fv_peak_mb']:>6.0f} {row['geom_peak_mb']:>7.0f} "
            f"{row['traced_vs_geom_max_m']:>9.1e}"
        )
    write_json(args.out / "points.json", results)
    print(f"\nwrote {args.out / 'points.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
