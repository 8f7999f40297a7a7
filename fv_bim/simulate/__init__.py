"""Simulated captures of planned IFC elements, moved by an injected as-built deviation.

What the camera would see of a frame built slightly wrong: each member's seen face (the
member's planar face parallel to the side of the frame that faces the camera) becomes a
:class:`fv_vision.sim.FrameShape` extruded through the member's depth, is moved by the
deviation (the whole assembly, or one member), and is rendered with the surveyed stakes as
round targets by :func:`fv_vision.sim.simulate_scene`. The result carries its truth: the
planned and as-built faces in the project and camera frames, and where each stake appears
in the image (the observations ``fv register`` and ``fv check`` read).

One idea per module:

- :mod:`~fv_bim.simulate.pose`: where the camera stands (:class:`CameraPose`,
  :func:`look_at`, :func:`camera_facing`);
- :mod:`~fv_bim.simulate.moves`: the injected deviation (:class:`Move`);
- :mod:`~fv_bim.simulate.inputs`: reading ``POSE.json`` and ``DEV.json``
  (:func:`read_camera`, :func:`read_moves`), field by field, sizes bounded;
- :mod:`~fv_bim.simulate.scene`: building and rendering the scene (:func:`simulate`);
- :mod:`~fv_bim.simulate.result`: what it gives and its files (:class:`Simulation`,
  :func:`write_simulation`, all three files or none).

Frames: the camera pose is camera -> project, (4, 4) float64, metres (camera frame as
librealsense: x right, y down, z forward). A member's local frame has its seen face at
z = 0, local x and y in the face (:class:`fv_bim.faces.FacePolygon` ``axes``) and z along
the face's outward normal; its pose is local -> project.

Deviation (``DEV.json``): ``{"moves": [{"element": GUID, "shift": [dx, dy, dz],
"rotate_deg": a, "axis": [ax, ay, az]}]}``, metres and degrees, project frame. A move turns
the element by ``rotate_deg`` about ``axis`` (default: its seen face's normal, a turn in the
face's plane) through the centroid of its seen face, then shifts it; moves apply in order,
each about the centroid where the earlier moves left the element.

Example: the sample square frame seen from 1.5 m, shifted 10 mm along project x.

    >>> from fv_bim.model import open_model
    >>> from fv_samples import sample_path
    >>> model = open_model(sample_path("square_extrusion.ifc"))
    >>> frame = "2wm$rOUkDVYxf97ugwTJKF"
    >>> camera = CameraPose(camera_facing(model, frame, distance=1.5), width=212, height=120,
    ...                     frames=1, noise=False)
    >>> run = simulate(model, [frame], camera, moves=[Move(frame, shift=(0.01, 0, 0))])
    >>> [len(element.members) for element in run.elements]
    [4]
    >>> shift = run.elements[0].as_built_loops[0] - run.elements[0].planned_loops[0]
    >>> shift.mean(axis=0).round(6).tolist()
    [0.01, 0.0, 0.0]
    >>> sorted(run.observations)
    ['S1', 'S2', 'S3', 'S4', 'S5']
"""

from __future__ import annotations

from .inputs import read_camera, read_moves
from .moves import Move
from .pose import CameraPose, camera_facing, look_at
from .result import SimulatedElement, SimulatedMember, Simulation, write_simulation
from .scene import GRID, simulate

__all__ = [
    "CameraPose",
    "GRID",
    "Move",
    "SimulatedMember",
    "SimulatedElement",
    "Simulation",
    "read_camera",
    "read_moves",
    "look_at",
    "camera_facing",
    "simulate",
    "write_simulation",
]
