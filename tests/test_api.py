"""The packages' public API: every re-exported name resolves, imports stay cheap, and the
vision half never pulls in IFC code."""

from __future__ import annotations

import subprocess
import sys

import pytest

import fv_bim
import fv_vision


@pytest.mark.parametrize("package", [fv_vision, fv_bim], ids=lambda p: p.__name__)
def test_every_exported_name_resolves_to_a_documented_object(package):
    for name in package.__all__:
        value = getattr(package, name)
        assert value.__doc__, f"{package.__name__}.{name} has no docstring"
    assert set(package.__all__) <= set(dir(package))
    with pytest.raises(AttributeError, match="no attribute 'nothing_here'"):
        package.nothing_here  # noqa: B018


def _imported_after(code: str) -> set[str]:
    out = subprocess.run(
        [sys.executable, "-c", f"import sys; {code}; print(' '.join(sys.modules))"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    return set(out.split())


def test_importing_a_package_loads_none_of_the_heavy_libraries():
    loaded = _imported_after("import fv_vision, fv_bim, fv_vision.errors")
    assert not loaded & {"numpy", "cv2", "scipy", "ifcopenshell", "shapely", "pyrealsense2"}


def test_the_vision_half_never_imports_ifc_code():
    modules = [
        "capture", "camera", "filters", "plane", "outline", "extract", "metrics", "overlay",
        "observe", "sim", "errors", "output", "transforms", "geometry", "lazy",
    ]  # fmt: skip
    loaded = _imported_after("; ".join(f"import fv_vision.{m}" for m in modules))
    assert "fv_vision.observe" in loaded
    assert not {m for m in loaded if m.split(".")[0] in ("ifcopenshell", "fv_bim")}
