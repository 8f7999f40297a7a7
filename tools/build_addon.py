"""Build the FrameVision Blender extension zip (Blender 4.2 – 5.0, Python 3.11).

    python tools/build_addon.py [--platform linux-x64] [--out dist] [--no-deps]

The zip holds ``blender_addon/`` (manifest at its root) and, as the extension manual
prescribes, the wheels Blender lacks under ``wheels/`` listed in the manifest's ``wheels``:
framevision itself (``pip wheel . --no-deps``) and its dependencies from pyproject.toml
(ifcopenshell, opencv-python-headless, scipy, shapely and theirs) downloaded from PyPI for
the platform — except numpy, which Blender ships. ``--no-deps`` bundles framevision alone
(for a Blender whose Python already has the dependencies, and for quick tests). Install the
zip in Blender with *Edit → Preferences → Get Extensions → Install from Disk*.
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
import tomllib
import zipfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
ADDON = REPO / "blender_addon"
PYTHON = "3.11"  # Blender 4.2 LTS to 5.0 embed Python 3.11
#: Blender platform name → pip platform tags for wheels.
PLATFORMS = {
    "linux-x64": (
        "manylinux_2_28_x86_64",
        "manylinux_2_17_x86_64",
        "manylinux2014_x86_64",
        "manylinux_2_31_x86_64",
        "manylinux_2_27_x86_64",
        "linux_x86_64",
    ),
    "windows-x64": ("win_amd64",),
    "macos-arm64": (
        "macosx_11_0_arm64",
        "macosx_12_0_arm64",
        "macosx_13_0_arm64",
        "macosx_14_0_arm64",
    ),
    "macos-x64": (
        "macosx_10_9_x86_64",
        "macosx_10_15_x86_64",
        "macosx_11_0_x86_64",
        "macosx_12_0_x86_64",
    ),
}
#: Blender ships these; bundling them would shadow its own.
SHIPPED = ("numpy",)
#: Dependencies only ``fv batch`` uses (a cluster, a terminal progress bar, YAML manifests):
#: the add-on never imports them, so they stay out of its zip.
NOT_IN_ADDON = ("dask", "tqdm", "pyyaml")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--platform", choices=sorted(PLATFORMS), default="linux-x64")
    parser.add_argument("--out", type=Path, default=REPO / "dist", help="folder for the zip")
    parser.add_argument("--no-deps", action="store_true", help="bundle framevision's wheel only")
    args = parser.parse_args(argv)
    zip_path = build(args.out, platform=args.platform, deps=not args.no_deps)
    print(zip_path)
    return 0


def build(out: Path, *, platform: str = "linux-x64", deps: bool = True) -> Path:
    """Build the zip in ``out`` (created if missing); returns its path."""
    out.mkdir(parents=True, exist_ok=True)
    project = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    with tempfile.TemporaryDirectory(prefix="fv-addon-") as tmp:
        wheels = Path(tmp) / "wheels"
        source = Path(tmp) / "source"
        # Build from a copy: setuptools builds in the tree and would leave build/ behind.
        shutil.copytree(
            REPO,
            source,
            ignore=shutil.ignore_patterns(
                ".git", "build", "dist", "*.egg-info", "__pycache__", ".*cache", "tests"
            ),
        )
        _pip("wheel", str(source), "--no-deps", "-w", str(wheels))
        if deps:
            _download(
                wheels,
                [d for d in project["dependencies"] if _name(d) not in (*SHIPPED, *NOT_IN_ADDON)],
                platform,
            )
        for shipped in SHIPPED:
            for wheel in wheels.glob(f"{shipped}-*.whl"):
                wheel.unlink()
        names = sorted(w.name for w in wheels.glob("*.whl"))
        zip_path = out / f"framevision-{project['version']}-{platform}.zip"
        tmp_zip = zip_path.with_suffix(".zip.part")
        with zipfile.ZipFile(tmp_zip, "w", zipfile.ZIP_DEFLATED) as archive:
            archive.writestr("blender_manifest.toml", manifest(names, platform))
            for source in sorted(ADDON.glob("*.py")):
                archive.write(source, source.name)
            for name in names:
                archive.write(wheels / name, f"wheels/{name}", compress_type=zipfile.ZIP_STORED)
        tmp_zip.replace(zip_path)
    return zip_path


def manifest(wheels: list[str], platform: str) -> str:
    """The repository's manifest with the bundled ``wheels`` and the ``platforms`` added."""
    text = (ADDON / "blender_manifest.toml").read_text(encoding="utf-8")
    listed = ",\n".join(f'  "./wheels/{name}"' for name in wheels)
    extra = f'\nplatforms = ["{platform}"]\nwheels = [\n{listed},\n]\n'
    head, sep, tail = text.partition("\n[permissions]")
    return head.rstrip("\n") + "\n" + extra + sep + tail


def _download(folder: Path, requirements: list[str], platform: str) -> None:
    tags = [arg for tag in PLATFORMS[platform] for arg in ("--platform", tag)]
    _pip(
        "download",
        "--only-binary=:all:",
        "--python-version",
        PYTHON,
        "--implementation",
        "cp",
        *tags,
        "-d",
        str(folder),
        *requirements,
    )


def _pip(*args: str) -> None:
    subprocess.run(
        [sys.executable, "-m", "pip", "--disable-pip-version-check", *args],
        check=True,
        stdout=subprocess.DEVNULL,
    )


def _name(requirement: str) -> str:
    return re.split(r"[<>=!~ \[;]", requirement, maxsplit=1)[0].lower().replace("_", "-")


if __name__ == "__main__":
    sys.exit(main())
