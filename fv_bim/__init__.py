"""FrameVision's BIM half: the plan in IFC, the camera registered into it, the check written back.

The plan is an IFC file (IFC2X3, IFC4, IFC4X3), opened once into a :class:`Model` that
converts project units to metres. From it:

- :mod:`~fv_bim.dread` traces each element's planned cartesian points through the entity
  chain (product → representation → Brep, mapped item or extrusion → faces → loops →
  points, with placements): :func:`trace_element`, :func:`trace_model`;
- :mod:`~fv_bim.faces` unites the members' faces into the face a camera sees
  (:func:`frame_face`); :mod:`~fv_bim.targets` puts robot targets on it
  (:func:`target_points`);
- :mod:`~fv_bim.stakes` and :mod:`~fv_bim.georef` give the surveyed stakes and their
  observations; :mod:`~fv_bim.register` fits the camera → project transform
  (:func:`register_capture`, :func:`register`, :func:`read_transform`);
- :mod:`~fv_bim.check` measures each planned face in the capture and compares
  (:func:`check_files`, :func:`check_capture`), with the records of :mod:`~fv_bim.results`
  (:class:`CheckRun`, :class:`ElementCheck`, :class:`Deviation`, :class:`Registration`);
- :mod:`~fv_bim.writeback` writes ``FV_AsBuiltDeviation`` into a new IFC
  (:func:`write_deviations`, :func:`annotate`, :func:`read_deviation`) and
  :mod:`~fv_bim.report` the JSON, HTML and terminal reports;
- :mod:`~fv_bim.simulate` renders what the camera would see of a plan built slightly wrong.

``fv_bim.cli`` is the ``fv`` command: it parses arguments, calls these, prints. Lengths are
metres inside and project units only at the IFC boundary. The names below are imported on
first use, so ``import fv_bim`` stays cheap.

Example: the bundled square frame, checked from its capture and stakes.

    >>> import fv_bim
    >>> from fv_samples import sample_path
    >>> model, run = fv_bim.check_files(sample_path("square_extrusion.ifc"),
    ...                                 sample_path("captures/square_ok.npz"),
    ...                                 obs_path=sample_path("captures/square_ok.obs.csv"),
    ...                                 elements=["2wm$rOUkDVYxf97ugwTJKF"])
    >>> run.passed, run.elements[0].deviation.hausdorff < 0.01
    (True, True)
"""

from __future__ import annotations

from fv_vision.lazy import lazy_exports

#: Public name -> the module that defines it.
_EXPORTS = {
    "Model": "model",
    "open_model": "model",
    "placement_matrix": "model",
    "parts_of": "model",
    "whole_of": "model",
    "ElementPoints": "dread",
    "trace_element": "dread",
    "trace_model": "dread",
    "frame_face": "faces",
    "target_points": "targets",
    "read_stakes": "stakes",
    "read_observations": "stakes",
    "observe": "stakes",
    "stakes_from_model": "georef",
    "map_conversion": "georef",
    "register": "register",
    "register_capture": "register",
    "read_transform": "register",
    "check_files": "check",
    "check_capture": "check",
    "write_outputs": "check",
    "CheckRun": "results",
    "ElementCheck": "results",
    "Deviation": "results",
    "Registration": "results",
    "annotate": "writeback",
    "write_deviations": "writeback",
    "read_deviation": "writeback",
    "report_json": "report",
    "format_run": "report",
}

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
