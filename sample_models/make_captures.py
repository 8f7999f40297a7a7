"""Make the bundled sample captures: the paper's three frames seen by a simulated D455.

Run from the repository: ``python sample_models/make_captures.py``. It writes
``sample_models/captures/<name>.npz`` (30 frames, DESIGN.md's capture format) and
``captures/manifest.json`` with, per capture, the seed pixel, the pose and the true corners
(metres, camera frame) that ``fv demo`` compares against. Deterministic: the same files
come out every time.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from fv_vision import sim
from fv_vision.capture import save_capture

HERE = Path(__file__).resolve().parent
CAPTURES = HERE / "captures"

# name, frame, distance (m), yaw (degrees), what a reader of the demo should know
SAMPLES = (
    ("square_1m", "square", 1.0, 0.0, "0.8 x 0.8 m frame, 1 m away, facing the camera"),
    ("rectangle_2m_turned", "rectangle", 2.0, 25.0, "1.6 x 0.8 m frame, 2 m away, turned 25°"),
    ("pentagon_1500mm", "pentagon", 1.5, 0.0, "pentagon of 0.525 m sides, 1.5 m away"),
)


def seed_pixel(scene: sim.SimCapture, shape: sim.FrameShape) -> tuple[int, int]:
    """A pixel in the middle of the board along the outer loop's first edge."""
    a, b = shape.outer[0], shape.outer[1]
    direction = (b - a) / np.linalg.norm(b - a)
    inward = np.array([-direction[1], direction[0]])  # outer loops are counter-clockwise
    local = (a + b) / 2 + inward * sim.BOARD_FACE / 2
    camera = scene.pose @ np.array([local[0], local[1], 0.0, 1.0])
    u, v = scene.capture.intrinsics.project(camera[:3])
    return int(round(u)), int(round(v))


def main() -> None:
    CAPTURES.mkdir(exist_ok=True)
    entries = []
    for index, (name, frame, distance, yaw, description) in enumerate(SAMPLES):
        shape = sim.paper_frame(frame)
        pose = sim.pose_facing(distance, yaw_deg=yaw)
        scene = sim.simulate_capture(shape, pose, frames=30, seed=100 + index)
        save_capture(scene.capture, CAPTURES / f"{name}.npz")
        entries.append({
            "file": f"{name}.npz",
            "frame": frame,
            "description": description,
            "seed": list(seed_pixel(scene, shape)),
            "pose": np.round(pose, 12).tolist(),
            "truth": {
                "outer": np.round(scene.truth_outer, 9).tolist(),
                "holes": [np.round(h, 9).tolist() for h in scene.truth_holes],
            },
        })
        print(f"{name}.npz: {description}, seed {entries[-1]['seed']}")
    manifest = {"units": "m", "frame": "camera", "captures": entries}
    (CAPTURES / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")


if __name__ == "__main__":
    main()
