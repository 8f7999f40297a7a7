"""Make the bundled sample captures: the sample frames as built, seen by a simulated D455.

Run from the repository: ``python sample_models/make_captures.py``. For each sample below it
renders, with ``fv_bim.simulate``, what a D455 would record of the plan model's frame after
an injected as-built deviation, and writes into ``sample_models/captures/``:

- ``<name>.npz``, 30 frames 848x480 (DESIGN.md's capture format) with the left infrared, in
  which the stakes' AprilTags (the model's ``FV_Stake.Marker``) show: ``fv check`` and
  ``fv demo`` find the stakes there;
- ``<name>.obs.csv``, where each stake is seen (``name,u,v``), for the plain-stake path
  (``fv register --obs``, ``fv check --obs``);
- ``<name>.truth.json``, what was really built (the camera pose, the moves, the as-built
  face in the camera and project frames);

and ``captures/manifest.json``, which ``fv demo`` reads: per capture the model, the element,
the expected verdict at the default 20 mm tolerance, and a seed pixel on the frame face for
``fv extract``. Some samples are within tolerance and some are not. Deterministic: the same
files come out every time.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from fv_bim.georef import stake_markers_from_model
from fv_bim.model import open_model
from fv_bim.simulate import CameraPose, Move, camera_facing, simulate, write_simulation

HERE = Path(__file__).resolve().parent
CAPTURES = HERE / "captures"

# GlobalIds of the sample assemblies and members (sample_models/README.md).
SQUARE = "2wm$rOUkDVYxf97ugwTJKF"
RECTANGLE = "0phgXNje1PWPPAgyrtMffC"
PENTAGON = "0FhvqkWMfQFfFQzXL4Dwmc"
STUD_WALL = "3zMXg0jFrK8ARQvKAY0Kx4"

# name, model, element, camera (distance m, yaw degrees, roll degrees), moves, description,
# the verdict the sample is built to show at the default 20 mm tolerance
SAMPLES = (
    (
        "square_ok",
        "square_extrusion.ifc",
        SQUARE,
        (1.5, 0.0, 0.0),
        (),
        "0.8 x 0.8 m frame, built as planned, 1.5 m away",
        "PASS",
    ),
    (
        "pentagon_shift_10mm",
        "pentagon_extrusion.ifc",
        PENTAGON,
        (1.5, 10.0, 0.0),
        ({"shift": (0.010, 0.0, 0.0)},),
        "pentagon frame (0.525 m sides), 10 mm off along project x, 1.5 m away",
        "PASS",
    ),
    (
        "rectangle_stud_25mm",
        "rectangle_extrusion.ifc",
        RECTANGLE,
        (2.0, -15.0, 0.0),
        ({"member": "centre", "along_frame": 0.025},),
        "1.6 x 0.8 m frame whose centre stud is 25 mm off its layout, 2 m away, turned 15°",
        "FAIL",
    ),
    (
        "stud_wall_rotated_2deg",
        "stud_wall_mm.ifc",
        STUD_WALL,
        (2.2, 0.0, 90.0),
        ({"rotate_deg": 2.0},),
        "2.4 x 1.2 m stud wall (mm model) turned 2° in its plane, 2.2 m away, camera in portrait",
        "FAIL",
    ),
)


def _moves(model, element: str, specs) -> list[Move]:
    """Moves from the sample specs: a shift (project frame), a turn in the face's plane, or a
    shift of the centre member along the frame's width."""
    moves = []
    for spec in specs:
        if spec.get("member") == "centre":
            shift = _frame_x(model, element) * spec["along_frame"]
            moves.append(Move(_centre_member(model, element), shift=tuple(shift)))
        else:
            moves.append(
                Move(
                    element,
                    shift=spec.get("shift", (0.0, 0.0, 0.0)),
                    rotate_deg=spec.get("rotate_deg", 0.0),
                )
            )
    return moves


def _centre_member(model, element: str) -> str:
    """The member whose seen face is nearest the middle of the frame's face."""
    from fv_bim.faces import frame_face

    face = frame_face(model, element)
    middle = face.from_plane(np.array(face.polygon.centroid.coords))[0]
    centres = {f.member: np.vstack(f.loops).mean(axis=0) for f in face.group.faces}
    return min(centres, key=lambda member: np.linalg.norm(centres[member] - middle))


def _frame_x(model, element: str) -> np.ndarray:
    """The frame's horizontal direction in the project frame (the face's width axis)."""
    from fv_bim.faces import frame_face

    axes = frame_face(model, element).axes
    horizontal = axes[np.argmin(np.abs(axes[:, 2]))]
    return horizontal / np.linalg.norm(horizontal)


def _seed_pixel(truth: dict, intrinsics) -> list[int]:
    """A pixel on the frame's face: between the first outer corner and its nearest hole corner."""
    element = truth["elements"][0]["as_built"]["camera"]
    outer, holes = np.asarray(element["outer"]), [np.asarray(h) for h in element["holes"]]
    corner = outer[0]
    inner = min((p for h in holes for p in h), key=lambda p: np.linalg.norm(p - corner))
    u, v = intrinsics.project((corner + inner) / 2)
    return [int(round(u)), int(round(v))]


def main() -> None:
    CAPTURES.mkdir(exist_ok=True)
    entries = []
    for index, sample in enumerate(SAMPLES):
        name, model_file, element, (distance, yaw, roll), specs, description, verdict = sample
        model = open_model(HERE / model_file)
        camera = CameraPose(
            camera_facing(model, element, distance=distance, yaw_deg=yaw, roll_deg=roll),
            frames=30,
            seed=200 + index,
        )
        # The stakes carry the AprilTags the model names, so the capture's infrared shows them.
        markers = stake_markers_from_model(model)
        run = simulate(
            model, [element], camera, moves=_moves(model, element, specs), markers=markers
        )
        out, _, truth_path = write_simulation(run, CAPTURES / f"{name}.npz")
        truth = json.loads(truth_path.read_text())
        truth["model"] = f"../{model_file}"  # relative to the captures folder, not this machine
        truth_path.write_text(json.dumps(truth, indent=2) + "\n")
        entries.append(
            {
                "name": name,
                "capture": f"{name}.npz",
                "observations": f"{name}.obs.csv",
                "truth": f"{name}.truth.json",
                "model": model_file,
                "stakes": model_file.replace(".ifc", "_stakes.csv"),
                "element": element,
                "description": description,
                "verdict": verdict,
                "seed": _seed_pixel(truth, camera.intrinsics),
            }
        )
        print(f"{out.name}: {description}")
    manifest = {"tolerance": 0.02, "captures": entries}
    (CAPTURES / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")


if __name__ == "__main__":
    main()
