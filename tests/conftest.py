"""Shared test fixtures: where the third-party data lives, temporary homes for Blender."""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
from pathlib import Path

import pytest
from hypothesis import settings

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"
SAMPLE_MODELS = REPO / "sample_models"

# Blender as a module writes into the home folder unless told otherwise; this must happen
# before any test imports bpy.
_blender_home = tempfile.mkdtemp(prefix="fv-blender-")
atexit.register(shutil.rmtree, _blender_home, ignore_errors=True)
os.environ.setdefault("BLENDER_USER_RESOURCES", os.path.join(_blender_home, "resources"))
os.environ.setdefault("XDG_CACHE_HOME", os.path.join(_blender_home, "cache"))


def shared_data(relative: str) -> Path:
    """A path under ../shared/data, or skip the test with the reason when it is absent."""
    path = SHARED_DATA / relative
    if not path.exists():
        pytest.skip(f"third-party test data {path} is not present (../shared/data beside the repo)")
    return path


@pytest.fixture
def d435_bag() -> Path:
    """The real D435 recording from librealsense's unit tests (ROS1 .bag, one frameset)."""
    return shared_data("depth/librealsense_corner_walls_d435/single_depth_color_640x480.bag")


@pytest.fixture
def ifc_dir() -> Path:
    """The folder of real IFC exports."""
    return shared_data("ifc")


# Property tests draw the same examples on every run and every machine, so CI cannot fail on
# an example a previous run never met (a failing example found while developing is kept as an
# explicit test, or noted on its issue).
settings.register_profile("reproducible", derandomize=True, database=None)
settings.load_profile("reproducible")
