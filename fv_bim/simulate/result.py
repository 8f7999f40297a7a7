"""What a simulation gives: the render, the planned and as-built faces, the stakes' pixels,
and the three files that carry them (capture, observations CSV, truth JSON).

Frames: a member's local frame has its seen face at z = 0, local x and y in the face
(:class:`fv_bim.faces.FacePolygon` ``axes``) and z along the face's outward normal; its
poses are local -> project, (4, 4) float64, metres. The truth JSON gives every face in the
project and the camera frames.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from fv_vision.capture import save_capture
from fv_vision.errors import FvError
from fv_vision.output import all_or_nothing, write_json, write_text
from fv_vision.sim import FrameShape, SceneCapture
from fv_vision.transforms import apply

from .moves import Move
from .pose import CameraPose

__all__ = ["SimulatedMember", "SimulatedElement", "Simulation", "write_simulation"]


@dataclasses.dataclass(frozen=True, eq=False)
class SimulatedMember:
    """One rendered member: its seen face as a prism, planned and as built.

    shape : the seen face in the member's local 2-D frame, extruded by the member's depth
    along the face normal. planned, as_built : (4, 4) float64, local -> project.
    """

    global_id: str
    ifc_class: str
    name: str | None
    shape: FrameShape
    planned: np.ndarray
    as_built: np.ndarray

    def loops(self, pose: np.ndarray) -> tuple[np.ndarray, ...]:
        """The seen face's loops (outer first), each (K, 3) float64, through ``pose``
        (local -> the frame wanted: ``planned``, ``as_built`` or camera)."""
        return tuple(apply(pose, _lift(ring)) for ring in self.shape.rings)

    def face_centroid(self, pose: np.ndarray) -> np.ndarray:
        """(3,) float64 the seen face's area centroid through ``pose`` (local -> a frame)."""
        return apply(pose, _lift(np.array(self.shape.polygon.centroid.coords)))[0]

    @property
    def centroid(self) -> np.ndarray:
        """(3,) the as-built seen face's area centroid, metres, project frame."""
        return self.face_centroid(self.as_built)


@dataclasses.dataclass(frozen=True, eq=False)
class SimulatedElement:
    """One requested element: its members and its seen face, planned and as built.

    planned_loops, as_built_loops : outer loop then holes, each (K, 3) float64, metres,
    project frame. The as-built face is the union of the members' as-built faces in the
    plane the element's own moves put its planned face in (members moved out of that plane
    are projected onto it). pixels : how many depth pixels see the members' seen faces.
    """

    global_id: str
    ifc_class: str
    name: str | None
    members: tuple[SimulatedMember, ...]
    planned_loops: tuple[np.ndarray, ...]
    as_built_loops: tuple[np.ndarray, ...]
    normal: np.ndarray
    pixels: int = 0


@dataclasses.dataclass(frozen=True, eq=False)
class Simulation:
    """A simulated capture of planned elements, with its truth.

    scene : the render (:class:`fv_vision.sim.SceneCapture`; solid i is the i-th member over
    all elements in order, target k the k-th stake in ``stakes`` order). stakes : name ->
    (3,) metres, project frame. observations : name -> (2,) (u, v) pixels of the visible
    stakes. hidden : name -> why a stake is not observed.
    """

    model_path: str
    scene: SceneCapture
    camera: CameraPose
    elements: tuple[SimulatedElement, ...]
    moves: tuple[Move, ...]
    stakes: dict[str, np.ndarray]
    observations: dict[str, np.ndarray]
    hidden: dict[str, str]
    wall_distance: float | None

    def observations_csv(self) -> str:
        """DESIGN.md's observations CSV, ``name,u,v``, pixels to 1e-4."""
        rows = ["name,u,v"] + [
            f"{name},{u:.4f},{v:.4f}" for name, (u, v) in self.observations.items()
        ]
        return "\n".join(rows) + "\n"

    def truth_json(self) -> dict:
        """The truth: camera, moves, per element and member the planned and as-built faces in
        the project and camera frames, and each stake with its pixel. Metres."""
        to_camera = self.camera.to_camera
        stakes = []
        for k, (name, point) in enumerate(self.stakes.items()):
            seen = name in self.observations
            stakes.append(
                {
                    "name": name,
                    "project": point.tolist(),
                    "camera": self.scene.targets[k].tolist(),
                    "pixel": self.observations[name].tolist() if seen else None,
                    "visible": seen,
                    "reason": self.hidden.get(name, ""),
                }
            )
        return {
            "model": self.model_path,
            "units": "m",
            "camera": self.camera.to_json(),
            "wall_distance": self.wall_distance,
            "moves": [move.to_json() for move in self.moves],
            "elements": [_element_json(element, to_camera) for element in self.elements],
            "stakes": stakes,
        }


def _element_json(element: SimulatedElement, to_camera: np.ndarray) -> dict:
    return {
        "global_id": element.global_id,
        "ifc_class": element.ifc_class,
        "name": element.name,
        "pixels": element.pixels,
        "planned": _loops_json(element.planned_loops, to_camera),
        "as_built": _loops_json(element.as_built_loops, to_camera),
        "members": [
            {
                "global_id": member.global_id,
                "ifc_class": member.ifc_class,
                "name": member.name,
                "depth": member.shape.board_depth,
                "planned": _loops_json(member.loops(member.planned), to_camera),
                "as_built": _loops_json(member.loops(member.as_built), to_camera),
                "pose": (to_camera @ member.as_built).tolist(),
            }
            for member in element.members
        ],
    }


def _loops_json(loops: Sequence[np.ndarray], to_camera: np.ndarray) -> dict:
    def frame(matrix):
        rings = [apply(matrix, loop).tolist() for loop in loops]
        return {"outer": rings[0], "holes": rings[1:]}

    return {"project": frame(np.eye(4)), "camera": frame(to_camera)}


def _lift(ring: np.ndarray) -> np.ndarray:
    """(K, 2) local face coordinates -> (K, 3) with z = 0, the face's plane."""
    ring = np.asarray(ring, dtype=np.float64)
    return np.column_stack([ring, np.zeros(len(ring))])


def write_simulation(
    run: Simulation,
    out: str | os.PathLike,
    *,
    obs: str | os.PathLike | None = None,
    truth: str | os.PathLike | None = None,
    inputs: tuple = (),
) -> tuple[Path, Path, Path]:
    """Write the capture ``.npz``, the observations CSV (default ``<out stem>.obs.csv``) and
    the truth JSON (default ``<out stem>.truth.json``) beside it, all or none: each is
    written to a temporary file beside its output first, and they replace the outputs only
    when all three are complete (:func:`fv_vision.output.all_or_nothing`), so a folder that
    cannot be written leaves no capture without its truth. Returns the three paths."""
    out = Path(out)
    if out.suffix.lower() != ".npz":
        raise FvError(f"{out}: the capture is written as .npz; expected a path ending in .npz.")
    obs = Path(obs) if obs is not None else out.with_suffix(".obs.csv")
    truth = Path(truth) if truth is not None else out.with_suffix(".truth.json")
    if len({out.resolve(), obs.resolve(), truth.resolve()}) < 3:
        raise FvError(f"{out}: the capture, observations and truth need three different paths.")
    with all_or_nothing([out, obs, truth], inputs=inputs) as (out_tmp, obs_tmp, truth_tmp):
        save_capture(run.scene.capture, out_tmp)
        write_text(obs_tmp, run.observations_csv())
        write_json(truth_tmp, run.truth_json())
    return out, obs, truth
