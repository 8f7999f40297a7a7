"""Headless check in Blender: ``fv check`` plus the coloured scene as a .blend and a render.

Run with Blender::

    blender -b --python-exit-code 2 -P blender_addon/batch.py -- MODEL.ifc CAPTURE \\
        --obs O.csv [--stakes S.csv] --element GUID ... --out OUT.ifc \\
        [--blend OUT.blend] [--render OUT.png] [--overview OUT.png] [--engine WORKBENCH|CYCLES]

or with the ``bpy`` module from PyPI: ``python blender_addon/batch.py -- ...`` (the same
arguments). Exit status as ``fv check``: 0 every element within tolerance, 1 some not, 2 bad
input (one sentence on stderr, nothing written). ``--python-exit-code 2`` makes Blender
return 2 also for an unexpected Python error (Blender returns 0 after one otherwise).

The check itself is ``fv check``'s (``fv_bim.check.check_files`` and ``write_outputs``);
this script adds the scene: the plan coloured by deviation, the as-built outlines, the
measured plane's points and the camera at the registered pose.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from pathlib import Path


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="batch.py",
        description="fv check inside Blender: the new IFC, and the coloured scene as .blend and PNG.",
    )
    p.add_argument("model", help="the plan, an IFC file (never overwritten)")
    p.add_argument("capture", help="capture: .npz, .bag, .db3 or a folder of 16-bit PNGs")
    p.add_argument("--stakes", metavar="S.csv", help="surveyed stakes; default: the model's stakes")
    p.add_argument("--stakes-crs", choices=("project", "map"), default="project")
    p.add_argument("--obs", required=True, metavar="O.csv", help="the stakes' observations")
    p.add_argument("--element", nargs="+", required=True, metavar="GUID", help="elements to check")
    p.add_argument("--tolerance", default="0.02", metavar="LENGTH", help="metres, or with mm/cm")
    p.add_argument("--similarity", action="store_true", help="fit a scale in the registration too")
    p.add_argument(
        "--out", required=True, metavar="OUT.ifc", help="the new IFC with the deviations"
    )
    p.add_argument("--report", metavar="R.json", help="write the JSON report")
    p.add_argument("--html", metavar="R.html", help="write the HTML report")
    p.add_argument("--blend", metavar="OUT.blend", help="save the coloured scene")
    p.add_argument("--render", metavar="OUT.png", help="render from the registered camera")
    p.add_argument("--overview", metavar="OUT.png", help="render from an overview camera")
    p.add_argument("--engine", choices=("WORKBENCH", "CYCLES"), default="WORKBENCH")
    p.add_argument("--width", type=int, default=480, help="render width in pixels (default 480)")
    return p


def script_args(argv: list[str]) -> list[str]:
    """The script's arguments: after ``--`` (blender, or python with one), else after argv[0].

    Example:
        >>> script_args(["blender", "-b", "-P", "batch.py", "--", "m.ifc"])
        ['m.ifc']
        >>> script_args(["batch.py", "m.ifc"])
        ['m.ifc']
    """
    return argv[argv.index("--") + 1 :] if "--" in argv else argv[1:]


def main(argv: list[str]) -> int:
    from fv_bim.check import EXIT_BAD_INPUT
    from fv_vision.errors import FvError

    try:
        args = parser().parse_args(argv)
    except SystemExit as stop:
        return EXIT_BAD_INPUT if stop.code else 0
    try:
        return check(args)
    except FvError as error:
        print(f"batch.py: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT


def check(args: argparse.Namespace) -> int:
    """Validate every output first, check, write the IFC and reports, then the scene."""
    import bpy

    from fv_bim.check import (
        EXIT_FAILED,
        EXIT_PASSED,
        check_files,
        check_tolerance,
        write_outputs,
    )
    from fv_bim.report import format_run
    from fv_bim.writeback import check_ifc_path
    from fv_vision.errors import FvError
    from fv_vision.output import check_output_paths

    addon = _addon()
    from fv_vision.units import parse_length

    tolerance = check_tolerance(parse_length(args.tolerance), name="--tolerance")
    inputs = tuple(p for p in (args.model, args.capture, args.stakes, args.obs) if p)
    outputs = [
        p for p in (args.out, args.report, args.html, args.blend, args.render, args.overview) if p
    ]
    for option, path, suffix in (
        ("--blend", args.blend, ".blend"),
        ("--render", args.render, ".png"),
        ("--overview", args.overview, ".png"),
    ):
        if path and Path(path).suffix.lower() != suffix:
            raise FvError(f"{option} {path}: expected a {suffix} file.")
    check_output_paths(outputs, inputs=inputs)
    check_ifc_path(args.out, inputs=inputs)

    model, run = check_files(
        args.model,
        args.capture,
        obs_path=args.obs,
        stakes_path=args.stakes,
        stakes_crs=args.stakes_crs,
        elements=args.element,
        tolerance=tolerance,
        similarity=args.similarity,
    )
    write_outputs(model, run, out=args.out, report=args.report, html=args.html, inputs=inputs)
    print(format_run(run))
    if args.blend or args.render or args.overview:
        _scene(bpy, addon, model, run, args, inputs)
    print(f"wrote {', '.join(outputs)}")
    return EXIT_PASSED if run.passed else EXIT_FAILED


def _scene(bpy, addon, model, run, args, inputs) -> None:
    """The check's scene through the add-on's own steps: the plan placed and shown, the run
    cached in the panel and shown (colours, outlines, planes, camera), then rendered/saved."""
    from fv_vision.capture import load_capture

    core, tool = (importlib.import_module(f"{addon.__name__}.{name}") for name in ("core", "tool"))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    _register(addon)
    scene = bpy.context.scene
    props = scene.framevision
    capture = load_capture(args.capture)
    session = tool.session(scene)
    session.use_model(model)
    session.capture, session.depth, session.registration, session.run = (
        capture,
        run.depth,
        run.registration,
        run,
    )
    props.model_path = str(Path(args.model).resolve())
    props.capture_path, props.obs_path = (
        str(Path(args.capture).resolve()),
        str(Path(args.obs).resolve()),
    )
    props.stakes_path = str(Path(args.stakes).resolve()) if args.stakes else ""
    plan, blender_scene = tool.StandalonePlan(scene, args.model), tool.BlenderScene(scene)
    core.place_plan(session, plan, blender_scene)
    props.cache_plan(plan)
    props.cache_capture(capture)
    props.cache_registration(run.registration)
    props.tolerance = run.tolerance
    props.cache_run(run)
    shown = core.show_check(session, plan, blender_scene)
    if args.render:
        tool.render(
            scene, shown["camera"], args.render, engine=args.engine, width=args.width, inputs=inputs
        )
    if args.overview:
        width, height = shown["camera"]["resolution"]
        camera = tool.overview_camera(
            scene,
            list(plan.get_objects(model).values()),
            toward=shown["camera"].matrix_world.translation,
            aspect=height / width,
        )
        camera["resolution"] = shown["camera"]["resolution"]
        tool.render(
            scene, camera, args.overview, engine=args.engine, width=args.width, inputs=inputs
        )
    if args.blend:
        scene.camera = shown["camera"]
        tool.save_blend(args.blend, inputs=inputs)


def _addon():
    """The add-on package this script belongs to (the repository's blender_addon, or the
    installed extension's folder), imported by its folder name."""
    here = Path(__file__).resolve().parent
    if str(here.parent) not in sys.path:
        sys.path.insert(0, str(here.parent))
    return importlib.import_module(here.name)


def _register(addon) -> None:
    import bpy

    if not hasattr(bpy.types.Scene, "framevision"):
        addon.register()


if __name__ == "__main__":
    status = main(script_args(sys.argv))
    sys.stdout.flush()
    sys.stderr.flush()
    # bpy can crash in its exit handlers (NOTES.md); the status is what callers rely on.
    os._exit(status)
