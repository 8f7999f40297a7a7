# A batch manifest for fv batch: the square sample frame's capture, checked with the stakes'
# AprilTags (no observations file) at 20 mm. Paths are relative to this file.
model: square_extrusion.ifc
tolerance: 20mm
captures:
  - capture: captures/square_ok.npz
    elements: ["2wm$rOUkDVYxf97ugwTJKF"]
