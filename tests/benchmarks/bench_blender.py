"""Speed of the Blender add-on: Check from the panel, and the headless batch run.

Run: ``python tests/benchmarks/bench_blender.py [--repeats 3] [--out tests/benchmarks/results]``.
Prints a table and writes ``blender.json``. Figures are the best of ``--repeats`` wall-clock
runs on this machine (other processes share its cores; the best run is the least disturbed):

- ``panel``: on the square sample frame, each panel operator in a running Blender (the bpy
  module): Open Model (builds the objects), Load Capture (loads and filters 30 frames),
  Register, and Check (measure, compare, colour, outline, plane points, camera); ``*_first_s``
  is the first click of a session (it imports the library's modules). Target for Check: under
  5 s.
- ``batch``: ``python blender_addon/batch.py -- ...`` on the same sample with ``--out``,
  ``--blend`` and ``--render`` (Workbench, 480 x 272), start-up of Python and Blender included;
  beside it ``fv check`` on the same input. Target for the batch run: under 10 s.
- ``bonsai``: the panel in real Bonsai 0.8.1 on bpy 4.2 (``tests/bonsai_session.py``'s
  ``project`` scenario, one Bonsai per process, the venv of ``tests/bonsai_env.py``) on the
  rectangle frame: each step the best of ``--repeats`` sessions, ``bonsai_start_s`` the start of
  Blender with Bonsai and the add-on. Its peer, ``rectangle_check_operator_s``, is Check on the
  same frame without Bonsai (bpy 5.0, this process), measured in the same run; both are a
  session's second Check. Left out when ``../shared/bonsai`` is absent.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
SAMPLES = REPO / "sample_models"
CAPTURES = SAMPLES / "captures"
GUID = "2wm$rOUkDVYxf97ugwTJKF"
RECTANGLE = ("rectangle_extrusion.ifc", "rectangle_stud_25mm", "0phgXNje1PWPPAgyrtMffC")
SESSION = REPO / "tests" / "bonsai_session.py"
LIMITS = {"check_operator_s": 5.0, "batch_s": 10.0}


def timed(repeats: int, run) -> tuple[float, float]:
    """(first, best) wall-clock seconds of ``repeats`` runs; the first pays for imports."""
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        run()
        times.append(time.perf_counter() - started)
    return times[0], min(times)


def best_of(repeats: int, run) -> float:
    return timed(repeats, run)[1]


def panel(repeats: int, sample=("square_extrusion.ifc", "square_ok", GUID)) -> dict:
    import bpy

    sys.path.insert(0, str(REPO))
    import blender_addon

    bpy.ops.wm.read_factory_settings(use_empty=True)
    if not hasattr(bpy.types.Scene, "framevision"):
        blender_addon.register()
    model, capture, guid = sample
    props = bpy.context.scene.framevision
    props.model_path = str(SAMPLES / model)
    props.capture_path = str(CAPTURES / f"{capture}.npz")
    props.obs_path = str(CAPTURES / f"{capture}.obs.csv")
    props.element_guid = guid
    steps = {
        "open_model_s": bpy.ops.fv.open_model,
        "load_capture_s": bpy.ops.fv.load_capture,
        "register_s": bpy.ops.fv.register,
        "check_operator_s": bpy.ops.fv.check,
    }
    figures = {}
    for name, step in steps.items():
        first, best = timed(repeats, step)
        figures[name] = best
        figures[name.replace("_s", "_first_s")] = first
    return figures


def batch(repeats: int) -> dict:
    with tempfile.TemporaryDirectory(prefix="fv-bench-") as tmp:
        env = dict(os.environ, BLENDER_USER_RESOURCES=f"{tmp}/res", XDG_CACHE_HOME=f"{tmp}/cache")
        inputs = [
            str(SAMPLES / "square_extrusion.ifc"),
            str(CAPTURES / "square_ok.npz"),
            "--obs",
            str(CAPTURES / "square_ok.obs.csv"),
            "--element",
            GUID,
        ]

        def run_batch():
            subprocess.run(
                [
                    sys.executable,
                    str(REPO / "blender_addon" / "batch.py"),
                    "--",
                    *inputs,
                    "--out",
                    f"{tmp}/o.ifc",
                    "--blend",
                    f"{tmp}/o.blend",
                    "--render",
                    f"{tmp}/o.png",
                ],
                env=env,
                check=True,
                capture_output=True,
            )

        def run_fv():
            subprocess.run(
                [sys.executable, "-m", "fv_bim.cli", "check", *inputs, "--out", f"{tmp}/f.ifc"],
                env=env,
                check=True,
                capture_output=True,
            )

        return {"batch_s": best_of(repeats, run_batch), "fv_check_s": best_of(repeats, run_fv)}


def bonsai(repeats: int) -> dict:
    """Each step of the project scenario in real Bonsai, the best of ``repeats`` sessions."""
    sys.path.insert(0, str(REPO / "tests"))
    import bonsai_env

    if not (bonsai_env.KIT / "setup.sh").is_file():
        print(f"bonsai: left out, no kit at {bonsai_env.KIT}")
        return {}
    python = bonsai_env.ensure_venv()
    best: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="fv-bench-bonsai-") as tmp:
        for _ in range(repeats):
            subprocess.run(
                [str(python), str(SESSION), "project", f"{tmp}/p.json", "--renders", tmp],
                env=dict(os.environ, PYTHONPATH=str(REPO)),
                check=True,
                capture_output=True,
            )
            for step, seconds in json.loads(Path(f"{tmp}/p.json").read_text())["seconds"].items():
                best[step] = min(best.get(step, math.inf), seconds)
    return {
        "bonsai_" + re.sub(r"\W+", "_", step).strip("_") + "_s": seconds
        for step, seconds in best.items()
        if not step.startswith("render")  # renders are the docs', not the panel's
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=REPO / "tests" / "benchmarks" / "results")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="fv-blender-") as home:
        os.environ.setdefault("BLENDER_USER_RESOURCES", f"{home}/res")
        os.environ.setdefault("XDG_CACHE_HOME", f"{home}/cache")
        figures = {**batch(args.repeats), **panel(args.repeats)}
        figures["rectangle_check_operator_s"] = panel(args.repeats, RECTANGLE)["check_operator_s"]
        figures |= bonsai(args.repeats)
        if "bonsai_fv_check_again_s" in figures:
            figures["bonsai_check_ratio"] = (
                figures["bonsai_fv_check_again_s"] / figures["rectangle_check_operator_s"]
            )
    import bpy

    from fv_vision.output import write_json

    figures |= {
        "repeats": args.repeats,
        "bpy": bpy.app.version_string,
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}",
    }
    for name, value in figures.items():
        limit = LIMITS.get(name)
        shown = value
        if isinstance(value, float):
            shown = f"{value:.2f}" + ("" if name.endswith("_ratio") else " s")
        print(f"{name:<24} {shown}" + (f"  (target < {limit:g} s)" if limit else ""))
    write_json(args.out / "blender.json", figures)
    return 0 if all(figures[k] < v for k, v in LIMITS.items()) else 1


if __name__ == "__main__":
    sys.exit(main())
