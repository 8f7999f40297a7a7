"""Author the sample plan models: the paper's three test frames and a stud wall panel.

Run ``python sample_models/make_samples.py [OUT_DIR]`` (default: this folder) to regenerate
every file listed in ``README.md``; the output is byte-identical from run to run, because the
GlobalIds are derived from names (uuid5), the header has a fixed timestamp and the IFC2X3
owner history has fixed dates. Each file is validated with ``ifcopenshell.validate`` (schema
and EXPRESS rules) before it is written.

The frames are built in a *frame frame*: x along the frame's width, z up, y into the frame
(the boards span y in [0, depth]; the camera stands on the -y side and sees the face y = 0).
The frame's assembly is placed at (12.0, 5.0, 0.0) rotated 30 degrees about Z inside a
storey at elevation 3.0 m, and each member has its own placement relative to the assembly,
so the placement chain site -> building -> storey -> assembly -> member matters.

Example:
    >>> spec = SQUARE.members[0]
    >>> spec.name, spec.length
    ('bottom rail', 0.8)
"""

from __future__ import annotations

import math
import sys
import uuid
from dataclasses import dataclass
from pathlib import Path

import ifcopenshell
import ifcopenshell.api.aggregate
import ifcopenshell.api.context
import ifcopenshell.api.geometry
import ifcopenshell.api.owner.settings
import ifcopenshell.api.pset
import ifcopenshell.api.root
import ifcopenshell.api.spatial
import ifcopenshell.api.unit
import ifcopenshell.guid
import ifcopenshell.validate
import numpy as np

from fv_vision.output import atomic_path, write_text

HERE = Path(__file__).resolve().parent

#: 2x4 board as laid in the paper's frames: 89 mm in the face plane, 38 mm deep.
BOARD_FACE = 0.089
BOARD_DEPTH = 0.038

STOREY_ELEVATION = 3.0
FRAME_ORIGIN = (12.0, 5.0, 0.0)
FRAME_ROTATION_DEG = 30.0

TIMESTAMP = "2026-01-01T00:00:00"
TIMESTAMP_UNIX = 1767225600
GUID_NAMESPACE = uuid.UUID("5b0e3c1e-2f0a-4d43-9a55-6672616d6576")


@dataclass(frozen=True)
class MemberSpec:
    """One board: a prism of ``profile`` (local XY, CCW) swept ``length`` along local +Z.

    ``placement`` is the (4, 4) float64 member -> frame transform, metres. ``rectangle``
    marks a centred width x depth rectangle, written as ``IfcRectangleProfileDef`` in the
    extrusion variant (else ``IfcArbitraryClosedProfileDef`` with a polyline).
    """

    name: str
    predefined_type: str
    placement: np.ndarray
    profile: np.ndarray
    length: float
    rectangle: bool


@dataclass(frozen=True)
class FrameSpec:
    """A frame (or wall panel) in the frame frame, with its stakes (name -> (3,) metres)."""

    name: str
    width: float
    height: float
    members: tuple[MemberSpec, ...]
    stakes: tuple[tuple[str, tuple[float, float, float]], ...]


@dataclass(frozen=True)
class ModelSpec:
    """One file to write: which frame, which body (brep or extrusion), schema and unit."""

    stem: str
    frame: FrameSpec
    body: str
    schema: str
    unit: str
    container: str


def _rect_member(name, predefined_type, start, direction, length, face, depth) -> MemberSpec:
    """A straight board from ``start`` (x, z) along ``direction`` in the face plane.

    Local Z runs along the board, local X lies in the face plane and local Y = Z x X is the
    frame's +y (into the frame); the origin is the centre of the start end.
    """
    dx, dz = direction
    z_axis = np.array([dx, 0.0, dz])
    x_axis = np.array([dz, 0.0, -dx])
    y_axis = np.cross(z_axis, x_axis)
    placement = np.eye(4)
    placement[:3, 0], placement[:3, 1], placement[:3, 2] = x_axis, y_axis, z_axis
    placement[:3, 3] = (start[0], depth / 2.0, start[1])
    half = np.array([face / 2.0, depth / 2.0])
    profile = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=float) * half
    return MemberSpec(name, predefined_type, placement, profile, float(length), True)


def _polygon_member(name, predefined_type, corners_xz, depth) -> MemberSpec:
    """A board cut to the polygon ``corners_xz`` (frame x, z) and ``depth`` deep along +y.

    Local Z is the frame's +y; local X runs along the polygon's first edge; the origin is
    the first corner on the face y = 0.
    """
    corners = np.column_stack([corners_xz[:, 0], np.zeros(len(corners_xz)), corners_xz[:, 1]])
    x_axis = corners[1] - corners[0]
    x_axis /= np.linalg.norm(x_axis)
    z_axis = np.array([0.0, 1.0, 0.0])
    y_axis = np.cross(z_axis, x_axis)
    placement = np.eye(4)
    placement[:3, 0], placement[:3, 1], placement[:3, 2] = x_axis, y_axis, z_axis
    placement[:3, 3] = corners[0]
    local = (corners - corners[0]) @ placement[:3, :3]
    profile = local[:, :2]
    if _signed_area(profile) < 0:
        profile = profile[::-1]
    return MemberSpec(name, predefined_type, placement, profile, float(depth), False)


def _signed_area(polygon: np.ndarray) -> float:
    x, y = polygon[:, 0], polygon[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _rectangular_frame(name: str, width: float, height: float, studs_x: tuple[float, ...]):
    """Rails across the full width, studs between them centred at ``studs_x``."""
    face, depth = BOARD_FACE, BOARD_DEPTH
    inner = height - 2 * face
    members = [
        _rect_member("bottom rail", "MEMBER", (0.0, face / 2), (1, 0), width, face, depth),
        _rect_member("top rail", "MEMBER", (0.0, height - face / 2), (1, 0), width, face, depth),
    ]
    for i, x in enumerate(studs_x):
        members.append(_rect_member(f"stud {i + 1}", "STUD", (x, face), (0, 1), inner, face, depth))
    return FrameSpec(name, width, height, tuple(members), _stakes(width, height))


def _pentagon_frame(side: float) -> FrameSpec:
    """A regular pentagon, vertex up, bottom edge on z = 0; mitred boards of face width."""
    circum = side / (2 * math.sin(math.pi / 5))
    apothem = circum * math.cos(math.pi / 5)
    inner_circum = (apothem - BOARD_FACE) / math.cos(math.pi / 5)
    width = 2 * circum * math.sin(2 * math.pi / 5)
    centre = np.array([width / 2, apothem])
    angles = np.radians(90.0 + 72.0 * np.arange(5))
    unit = np.column_stack([np.cos(angles), np.sin(angles)])
    outer = centre + circum * unit
    inner = centre + inner_circum * unit
    members = []
    for i in range(5):
        j = (i + 1) % 5
        corners = np.array([outer[i], outer[j], inner[j], inner[i]])
        members.append(_polygon_member(f"side {i + 1}", "MEMBER", corners, BOARD_DEPTH))
    height = circum + apothem
    return FrameSpec("pentagon", width, height, tuple(members), _stakes(width, height))


def _stud_wall() -> FrameSpec:
    """1.2 m long x 2.4 m high, 38 x 89 studs at 400 mm centres between 38 mm plates.

    End studs sit flush with the plate ends (centres 0.019 and 1.181 m); the two inner studs
    are at 0.400 and 0.800 m, the 400 mm layout measured from the wall's start.
    """
    face, depth, length, height = 0.038, 0.089, 1.2, 2.4
    inner = height - 2 * face
    members = [
        _rect_member("bottom plate", "PLATE", (0.0, face / 2), (1, 0), length, face, depth),
        _rect_member("top plate", "PLATE", (0.0, height - face / 2), (1, 0), length, face, depth),
    ]
    for i, x in enumerate((face / 2, 0.4, 0.8, length - face / 2)):
        members.append(_rect_member(f"stud {i + 1}", "STUD", (x, face), (0, 1), inner, face, depth))
    return FrameSpec("stud_wall", length, height, tuple(members), _stakes(length, height))


#: The AprilTag 36h11 id printed on each sample stake (the stakes CSV's marker column and
#: the annotations' FV_Stake.Marker). S5, on the floor in front of the frame, stays a plain
#: stake: a tag's plate there would hide the bottom rail from the camera.
STAKE_MARKERS = {"S1": 1, "S2": 2, "S3": 3, "S4": 4}


def _stakes(width: float, height: float) -> tuple[tuple[str, tuple[float, float, float]], ...]:
    """Five stakes around the frame, frame frame: two on the floor beside it, one on the floor
    in front, one left toward the camera, one high right behind the face. (S3 stays below the
    frame's top: higher, a camera 1.5 m away sees its tag cut by the image's top edge.)"""
    return (
        ("S1", (-0.30, 0.0, 0.0)),
        ("S2", (width + 0.30, 0.0, 0.0)),
        ("S3", (-0.30, -0.40, height - 0.10)),
        ("S4", (width + 0.25, 0.30, height + 0.30)),
        ("S5", (width / 2, -0.60, 0.0)),
    )


SQUARE = _rectangular_frame("square", 0.8, 0.8, (BOARD_FACE / 2, 0.8 - BOARD_FACE / 2))
RECTANGLE = _rectangular_frame("rectangle", 1.6, 0.8, (BOARD_FACE / 2, 0.8, 1.6 - BOARD_FACE / 2))
PENTAGON = _pentagon_frame(0.525)
STUD_WALL = _stud_wall()

MODELS = (
    ModelSpec("square_brep", SQUARE, "brep", "IFC4", "METRE", "IfcElementAssembly"),
    ModelSpec("square_extrusion", SQUARE, "extrusion", "IFC4", "METRE", "IfcElementAssembly"),
    ModelSpec("rectangle_brep", RECTANGLE, "brep", "IFC4", "METRE", "IfcElementAssembly"),
    ModelSpec("rectangle_extrusion", RECTANGLE, "extrusion", "IFC4", "METRE", "IfcElementAssembly"),
    ModelSpec("pentagon_brep", PENTAGON, "brep", "IFC4", "METRE", "IfcElementAssembly"),
    ModelSpec("pentagon_extrusion", PENTAGON, "extrusion", "IFC4", "METRE", "IfcElementAssembly"),
    ModelSpec(
        "square_extrusion_ifc2x3", SQUARE, "extrusion", "IFC2X3", "METRE", "IfcElementAssembly"
    ),
    ModelSpec("stud_wall_mm", STUD_WALL, "extrusion", "IFC4", "MILLIMETRE", "IfcWallElementedCase"),
)


def frame_to_project() -> np.ndarray:
    """The (4, 4) float64 frame frame -> project frame transform (metres) of every sample.

    Example:
        >>> np.round(frame_to_project() @ [0.0, 0.0, 0.0, 1.0], 6).tolist()
        [12.0, 5.0, 3.0, 1.0]
    """
    angle = math.radians(FRAME_ROTATION_DEG)
    matrix = np.eye(4)
    matrix[:2, :2] = [[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]]
    matrix[:3, 3] = (FRAME_ORIGIN[0], FRAME_ORIGIN[1], FRAME_ORIGIN[2] + STOREY_ELEVATION)
    return matrix


def guid_for(stem: str, key: str) -> str:
    """The fixed GlobalId of ``key`` (e.g. ``"assembly"``, ``"member/top rail"``) in ``stem``.

    Example:
        >>> guid_for("square_brep", "assembly") == guid_for("square_brep", "assembly")
        True
    """
    return ifcopenshell.guid.compress(uuid.uuid5(GUID_NAMESPACE, f"{stem}/{key}").hex)


class _Writer:
    """Builds one model; lengths go in metres and are scaled to the project unit here."""

    def __init__(self, spec: ModelSpec):
        self.spec = spec
        self.scale = 1000.0 if spec.unit == "MILLIMETRE" else 1.0
        self.file = ifcopenshell.file(schema=spec.schema)
        self.keys: dict[int, str] = {}
        self.placements: list[tuple] = []

    def length(self, value: float) -> float:
        return float(value) * self.scale

    def point(self, xyz) -> ifcopenshell.entity_instance:
        coords = tuple(self.length(v) for v in xyz)
        return self.file.createIfcCartesianPoint(coords)

    def direction(self, xyz) -> ifcopenshell.entity_instance:
        return self.file.createIfcDirection(tuple(float(v) for v in xyz))

    def axis_placement(self, matrix: np.ndarray) -> ifcopenshell.entity_instance:
        return self.file.createIfcAxis2Placement3D(
            self.point(matrix[:3, 3]), self.direction(matrix[:3, 2]), self.direction(matrix[:3, 0])
        )

    def local_placement(self, matrix, relative_to=None) -> ifcopenshell.entity_instance:
        return self.file.createIfcLocalPlacement(relative_to, self.axis_placement(matrix))

    def place(self, product, matrix: np.ndarray, parent) -> None:
        """Place ``product`` at ``matrix`` (metres) relative to ``parent``, once built."""
        self.placements.append((product, matrix, parent))

    def root(self, ifc_class: str, key: str, name: str, predefined_type=None):
        entity = ifcopenshell.api.root.create_entity(self.file, ifc_class=ifc_class, name=name)
        if predefined_type and hasattr(entity, "PredefinedType"):
            entity.PredefinedType = predefined_type
        self.keys[entity.id()] = key
        return entity

    def build(self) -> ifcopenshell.file:
        if self.spec.schema != "IFC2X3":
            return self._build()
        # IFC2X3 requires an owner history on every rooted entity; the API asks these
        # settings for it, and _freeze replaces its timestamped copies with one fixed one.
        self.history = self._owner_history()
        settings = ifcopenshell.api.owner.settings
        saved = settings.get_user, settings.get_application
        settings.get_user = lambda _file: self.history.OwningUser
        settings.get_application = lambda _file: self.history.OwningApplication
        try:
            return self._build()
        finally:
            settings.get_user, settings.get_application = saved

    def _build(self) -> ifcopenshell.file:
        spec, f = self.spec, self.file
        project = self.root("IfcProject", "project", "FrameVision samples")
        prefix = "MILLI" if spec.unit == "MILLIMETRE" else None
        length_unit = ifcopenshell.api.unit.add_si_unit(f, unit_type="LENGTHUNIT", prefix=prefix)
        ifcopenshell.api.unit.assign_unit(f, units=[length_unit])
        model_context = ifcopenshell.api.context.add_context(f, context_type="Model")
        self.body_context = ifcopenshell.api.context.add_context(
            f, "Model", "Body", "MODEL_VIEW", parent=model_context
        )
        self.annotation_context = ifcopenshell.api.context.add_context(
            f, "Model", "Annotation", "MODEL_VIEW", parent=model_context
        )
        site = self.root("IfcSite", "site", "Workshop site")
        building = self.root("IfcBuilding", "building", "Workshop")
        storey = self.root("IfcBuildingStorey", "storey", "Assembly floor")
        storey.Elevation = self.length(STOREY_ELEVATION)
        raised = np.eye(4)
        raised[2, 3] = STOREY_ELEVATION
        self.place(site, np.eye(4), None)
        self.place(building, np.eye(4), site)
        self.place(storey, raised, building)
        ifcopenshell.api.aggregate.assign_object(f, products=[site], relating_object=project)
        ifcopenshell.api.aggregate.assign_object(f, products=[building], relating_object=site)
        ifcopenshell.api.aggregate.assign_object(f, products=[storey], relating_object=building)

        frame = self._frame(storey)
        stakes = self._stakes(storey)
        ifcopenshell.api.spatial.assign_container(
            f, products=[frame, *stakes], relating_structure=storey
        )
        # The API re-bases placements it finds when relating products; placing last keeps
        # the placements exactly as written here and the output reproducible.
        for product, matrix, parent in self.placements:
            relative_to = parent.ObjectPlacement if parent is not None else None
            product.ObjectPlacement = self.local_placement(matrix, relative_to)
        self._stake_markers(stakes)
        self._freeze()
        return f

    def _frame(self, storey) -> ifcopenshell.entity_instance:
        spec = self.spec
        if spec.container == "IfcWallElementedCase":
            frame = self.root(spec.container, "assembly", f"{spec.frame.name} panel", "NOTDEFINED")
        else:
            frame = self.root(
                spec.container, "assembly", f"{spec.frame.name} frame", "BRACED_FRAME"
            )
        at_storey = frame_to_project()
        at_storey[2, 3] -= STOREY_ELEVATION
        self.place(frame, at_storey, storey)
        members = []
        for member_spec in spec.frame.members:
            member = self.root(
                "IfcMember",
                f"member/{member_spec.name}",
                member_spec.name,
                member_spec.predefined_type,
            )
            self.place(member, member_spec.placement, frame)
            body = self._brep(member_spec) if spec.body == "brep" else self._extrusion(member_spec)
            kind = "Brep" if spec.body == "brep" else "SweptSolid"
            representation = self.file.createIfcShapeRepresentation(
                self.body_context, "Body", kind, [body]
            )
            ifcopenshell.api.geometry.assign_representation(self.file, member, representation)
            members.append(member)
        ifcopenshell.api.aggregate.assign_object(self.file, products=members, relating_object=frame)
        return frame

    def _brep(self, member: MemberSpec) -> ifcopenshell.entity_instance:
        f = self.file
        profile = member.profile
        bottom = [self.point((x, y, 0.0)) for x, y in profile]
        top = [self.point((x, y, member.length)) for x, y in profile]
        loops = [bottom[::-1], top]
        count = len(profile)
        for i in range(count):
            j = (i + 1) % count
            loops.append([bottom[i], bottom[j], top[j], top[i]])
        faces = [
            f.createIfcFace([f.createIfcFaceOuterBound(f.createIfcPolyLoop(loop), True)])
            for loop in loops
        ]
        return f.createIfcFacetedBrep(f.createIfcClosedShell(faces))

    def _extrusion(self, member: MemberSpec) -> ifcopenshell.entity_instance:
        f = self.file
        if member.rectangle:
            x_dim, y_dim = (member.profile.max(axis=0) - member.profile.min(axis=0)).tolist()
            position = f.createIfcAxis2Placement2D(f.createIfcCartesianPoint((0.0, 0.0)), None)
            profile = f.createIfcRectangleProfileDef(
                "AREA", None, position, self.length(x_dim), self.length(y_dim)
            )
        else:
            points = [
                f.createIfcCartesianPoint(tuple(self.length(v) for v in p)) for p in member.profile
            ]
            polyline = f.createIfcPolyline([*points, points[0]])
            profile = f.createIfcArbitraryClosedProfileDef("AREA", None, polyline)
        origin = f.createIfcAxis2Placement3D(f.createIfcCartesianPoint((0.0, 0.0, 0.0)), None, None)
        return f.createIfcExtrudedAreaSolid(
            profile, origin, self.direction((0, 0, 1)), self.length(member.length)
        )

    def _stakes(self, storey) -> list[ifcopenshell.entity_instance]:
        to_storey = frame_to_project()
        to_storey[2, 3] -= STOREY_ELEVATION
        annotations = []
        for name, xyz in self.spec.frame.stakes:
            at = np.eye(4)
            at[:3, 3] = (to_storey @ [*xyz, 1.0])[:3]
            stake = self.root("IfcAnnotation", f"stake/{name}", name)
            stake.ObjectType = "Stake"
            self.place(stake, at, storey)
            representation = self.file.createIfcShapeRepresentation(
                self.annotation_context, "Annotation", "Point", [self.point((0.0, 0.0, 0.0))]
            )
            ifcopenshell.api.geometry.assign_representation(self.file, stake, representation)
            annotations.append(stake)
        return annotations

    def _stake_markers(self, stakes) -> None:
        """Each tagged stake's ``FV_Stake.Marker``; made last, so that the entities before
        keep their numbers (tests edit the files by them)."""
        for stake in stakes:
            if stake.Name in STAKE_MARKERS:
                pset = ifcopenshell.api.pset.add_pset(self.file, product=stake, name="FV_Stake")
                self.keys[pset.id()] = f"stake/{stake.Name}/FV_Stake"
                ifcopenshell.api.pset.edit_pset(
                    self.file, pset=pset, properties={"Marker": STAKE_MARKERS[stake.Name]}
                )

    def _freeze(self) -> None:
        """Fixed GlobalIds, header and (IFC2X3) owner history, for byte-identical output."""
        f = self.file
        stem = self.spec.stem
        # The API relates products through sets; list them in creation order instead.
        for relation in f.by_type("IfcRelAggregates"):
            relation.RelatedObjects = sorted(relation.RelatedObjects, key=lambda e: e.id())
        for relation in f.by_type("IfcRelContainedInSpatialStructure"):
            relation.RelatedElements = sorted(relation.RelatedElements, key=lambda e: e.id())
        for entity in f.by_type("IfcRoot"):
            key = self.keys.get(entity.id(), f"{entity.is_a()}/{entity.id()}")
            entity.GlobalId = guid_for(stem, key)
        if self.spec.schema == "IFC2X3":
            history = self.history
            stale = [h for h in f.by_type("IfcOwnerHistory") if h != history]
            for entity in f.by_type("IfcRoot"):
                entity.OwnerHistory = history
            for old in stale:
                f.remove(old)
        header = f.header
        header.file_name.name = f"{stem}.ifc"
        header.file_name.time_stamp = TIMESTAMP
        header.file_name.author = ("FrameVision",)
        header.file_name.organization = ("FrameVision",)
        header.file_name.preprocessor_version = "IfcOpenShell"
        header.file_name.originating_system = "FrameVision sample_models/make_samples.py"

    def _owner_history(self) -> ifcopenshell.entity_instance:
        f = self.file
        person = f.createIfcPerson(None, "FrameVision", None)
        organisation = f.createIfcOrganization(None, "FrameVision")
        user = f.createIfcPersonAndOrganization(person, organisation)
        application = f.createIfcApplication(
            organisation, "0.1", "FrameVision make_samples", "make_samples"
        )
        return f.createIfcOwnerHistory(
            user, application, None, "ADDED", TIMESTAMP_UNIX, user, application, TIMESTAMP_UNIX
        )


def build_model(spec: ModelSpec) -> ifcopenshell.file:
    """Build ``spec`` in memory (validated by :func:`validate_model` before writing)."""
    return _Writer(spec).build()


def validate_model(model: ifcopenshell.file) -> list[str]:
    """The error messages of ``ifcopenshell.validate`` (schema and EXPRESS rules); [] when valid."""
    logger = ifcopenshell.validate.json_logger()
    ifcopenshell.validate.validate(model, logger, express_rules=True)
    return [s["message"] for s in logger.statements if s["level"] in ("error", "critical")]


def stakes_project(frame: FrameSpec) -> list[tuple[str, np.ndarray]]:
    """The frame's stakes in the project frame: (name, (3,) float64 metres)."""
    matrix = frame_to_project()
    return [(name, (matrix @ [*xyz, 1.0])[:3]) for name, xyz in frame.stakes]


def stakes_csv(frame: FrameSpec) -> str:
    """The stakes CSV text (header ``name,x,y,z,marker``, metres, project frame, micrometre
    precision; the marker empty for a plain stake)."""
    rows = ["name,x,y,z,marker"]
    for name, xyz in stakes_project(frame):
        marker = STAKE_MARKERS.get(name, "")
        rows.append(f"{name}," + ",".join(f"{v:.6f}" for v in xyz) + f",{marker}")
    return "\n".join(rows) + "\n"


def readme(models=MODELS) -> str:
    """The README of sample_models/: the files, their assemblies' GlobalIds, the layouts."""
    lines = [
        "# Sample plan models",
        "",
        "Written by `python sample_models/make_samples.py` (do not edit by hand; regenerate).",
        "Each model is validated with `ifcopenshell.validate` (schema and EXPRESS rules).",
        "Regeneration is byte-identical (GlobalIds from uuid5 of names, fixed header time).",
        "",
        "| file | schema | unit | body | container | GlobalId | members |",
        "|---|---|---|---|---|---|---|",
    ]
    for spec in models:
        lines.append(
            f"| {spec.stem}.ifc | {spec.schema} | {spec.unit} | {spec.body} | {spec.container}"
            f" | `{guid_for(spec.stem, 'assembly')}` | {len(spec.frame.members)} |"
        )
    lines += [
        "",
        "Stakes: `<file stem>_stakes.csv` (header `name,x,y,z,marker`, metres, project frame) and",
        "the same points as `IfcAnnotation` (ObjectType `Stake`, Name = stake name) with a `Point`",
        "representation at the origin of their placement. S1 to S4 carry AprilTag 36h11 markers",
        "1 to 4 (the CSV's `marker` column; on the annotations the property set `FV_Stake`,",
        "property `Marker`, IfcInteger), so `fv check` finds them in a capture's infrared; S5, in",
        "front of the frame, is a plain stake.",
        "",
        "## Layout",
        "",
        "Frame frame: x along the width, z up from the floor, y into the frame; the boards fill",
        "y in [0, depth]; the camera stands on the -y side, 1-3 m away, and sees the face y = 0.",
        f"The assembly sits at {FRAME_ORIGIN} rotated {FRAME_ROTATION_DEG:g} degrees about Z in a",
        f"storey at elevation {STOREY_ELEVATION:g} m: frame (x, y, z) -> project (12 + x cos30 -",
        "y sin30, 5 + x sin30 + y cos30, 3 + z). The seen face's normal in the project frame is",
        "(0.5, -0.866, 0).",
        "",
        "- square: 0.8 x 0.8 m; rails across the full width, two 0.622 m studs between them;",
        "  one opening, inset 0.089 m. Boards 89 mm in the face, 38 mm deep.",
        "- rectangle: 1.6 x 0.8 m; as the square plus a centre stud at x = 0.8 m: two openings.",
        "- pentagon: regular, 0.525 m sides, vertex up, bottom edge on the floor; five mitred",
        "  boards (trapezoids); the opening is the pentagon inset by 0.089 m, parallel edges.",
        "- stud wall: 1.2 m long x 2.4 m high, 38 x 89 mm studs (38 mm in the face, 89 mm deep),",
        "  bottom and top plates 1.2 m long; stud centres at 0.019, 0.400, 0.800, 1.181 m (end",
        "  studs flush, 400 mm layout from the wall's start): three openings. Millimetre units;",
        "  the IfcWallElementedCase aggregates the IfcMembers (PLATE, STUD) directly.",
        "",
        "Brep variants: IfcFacetedBrep, 6 faces per board (the pentagon's boards too).",
        "Extrusion variants: straight boards are IfcRectangleProfileDef swept along their length;",
        "the pentagon's boards are IfcArbitraryClosedProfileDef (polyline) swept through the",
        "depth.",
        "",
        "Stakes, frame frame, W x H the frame's size: S1 (-0.30, 0, 0) and S2 (W + 0.30, 0, 0) on",
        "the floor beside the frame, S5 (W/2, -0.60, 0) on the floor in front, S3 (-0.25, -0.40,",
        "H + 0.20) high left toward the camera, S4 (W + 0.25, 0.30, H + 0.30) high right behind",
        "the face: not coplanar, in view of a camera 2-3 m in front (the stud wall needs 3 m).",
        "",
    ]
    return "\n".join(lines)


def write_samples(out_dir: Path = HERE, *, validate: bool = True) -> list[Path]:
    """Validate and write every model, its stakes CSV and the README into ``out_dir``.

    ``validate=False`` skips ``ifcopenshell.validate`` (about 3 s a model), for tests that
    only compare the output with the committed files.
    """
    written = []
    for spec in MODELS:
        model = build_model(spec)
        errors = validate_model(model) if validate else []
        if errors:
            raise RuntimeError(f"{spec.stem}.ifc does not validate: {errors[0]}")
        path = out_dir / f"{spec.stem}.ifc"
        with atomic_path(path) as tmp:
            model.write(str(tmp))
        written.append(path)
        written.append(write_text(out_dir / f"{spec.stem}_stakes.csv", stakes_csv(spec.frame)))
    written.append(write_text(out_dir / "README.md", readme()))
    return written


if __name__ == "__main__":
    target = Path(sys.argv[1]) if len(sys.argv) > 1 else HERE
    for written_path in write_samples(target):
        print(written_path)
