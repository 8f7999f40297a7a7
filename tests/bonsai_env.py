"""Real Bonsai for the tests: the virtual environment with bpy 4.2.0 and Bonsai 0.8.1.

``../shared/bonsai/setup.sh VENV`` builds it (Bonsai is not on PyPI; the kit holds its source,
pinned requirements and the recipe). :func:`ensure_venv` finds it, builds it when it is missing
or was built from another kit, precompiles Bonsai's modules (bpy stops Python writing
bytecode, and compiling Bonsai's 400 modules costs every session 9 s), and installs this
repository into it (``pip install --no-deps -e``) when it holds another checkout. The venv
lives outside the repository: ``$FV_BONSAI_VENV``, else ``~/.cache/framevision/bonsai-venv``.

Run it to prepare the venv ahead of the tests (as ``.ci/run`` does)::

    python3 tests/bonsai_env.py      # prints the venv's python
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: The kit: Bonsai's source, bpypolyskel, the pinned requirements and setup.sh.
KIT = REPO.parent / "shared" / "bonsai"
ENV_VAR = "FV_BONSAI_VENV"
DEFAULT_VENV = Path.home() / ".cache" / "framevision" / "bonsai-venv"
#: Written into the venv once it is built: which kit it was built from.
STAMP = "framevision-kit.json"
#: What the add-on's cloud export needs beside Bonsai's own packages (pure wheels and lazrs;
#: no numpy, which stays Bonsai's). Bonsai brings bcf-client itself.
CLOUD_PACKAGES = ("laspy>=2.5", "lazrs>=0.6", "plyfile>=1.0")


def venv_path() -> Path:
    """Where the Bonsai venv is (or will be built)."""
    return Path(os.environ.get(ENV_VAR) or DEFAULT_VENV).expanduser()


def bonsai_folder(venv: Path) -> Path:
    """The Bonsai add-on folder setup.sh unpacks into the venv."""
    return venv / "bonsai-src" / "bonsai"


def ensure_venv(*, log=sys.stderr) -> Path:
    """The Bonsai venv's python, after building the venv if needed and installing this
    repository into it. One build at a time (a lock beside the venv); a failed build leaves
    no venv behind. Raises FileNotFoundError when the kit is absent."""
    if not (KIT / "setup.sh").is_file():
        raise FileNotFoundError(f"{KIT}: no Bonsai kit (setup.sh) beside the repository.")
    venv = venv_path()
    venv.parent.mkdir(parents=True, exist_ok=True)
    with _locked(venv.parent / f".{venv.name}.lock"):
        stamp = _kit_stamp()
        if _read_stamp(venv) != stamp:
            _build(venv, stamp, log)
        python = venv / "bin" / "python"
        if not _installed_from_here(venv):
            print(f"bonsai_env: installing {REPO} into {venv}", file=log, flush=True)
            subprocess.run(
                [str(python), "-m", "pip", "install", "-q", "--no-deps", "-e", str(REPO)],
                check=True,
                stdout=log,
                stderr=log,
            )
        missing = subprocess.run(
            [str(python), "-c", "import laspy, lazrs, plyfile"], capture_output=True
        ).returncode
        if missing:
            print(f"bonsai_env: installing {', '.join(CLOUD_PACKAGES)}", file=log, flush=True)
            subprocess.run(
                [str(python), "-m", "pip", "install", "-q", "--no-deps", *CLOUD_PACKAGES],
                check=True,
                stdout=log,
                stderr=log,
            )
    return python


def _build(venv: Path, stamp: dict, log) -> None:
    print(f"bonsai_env: building {venv} with {KIT / 'setup.sh'}", file=log, flush=True)
    shutil.rmtree(venv, ignore_errors=True)
    try:
        subprocess.run(
            ["bash", str(KIT / "setup.sh"), str(venv)], check=True, stdout=log, stderr=log
        )
        subprocess.run(
            [str(venv / "bin" / "python"), "-m", "compileall", "-q", str(bonsai_folder(venv))],
            check=True,
            stdout=subprocess.DEVNULL,
            stderr=log,
        )
    except BaseException:
        shutil.rmtree(venv, ignore_errors=True)
        raise
    (venv / STAMP).write_text(json.dumps(stamp, indent=1))


def _kit_stamp() -> dict:
    """The kit's recipe and pins by content, its archives by name and size."""
    stamp = {
        name: hashlib.sha256((KIT / name).read_bytes()).hexdigest()
        for name in ("setup.sh", "requirements.txt")
    }
    stamp |= {p.name: p.stat().st_size for p in sorted(KIT.glob("*.tar.gz"))}
    stamp["python"] = os.environ.get("PYTHON", "python3.11")
    return stamp


def _read_stamp(venv: Path) -> dict | None:
    try:
        return json.loads((venv / STAMP).read_text())
    except (OSError, ValueError):
        return None


def _installed_from_here(venv: Path) -> bool:
    """Whether framevision is installed in the venv, editable, from this checkout."""
    for found in (venv / "lib").glob("python3*/site-packages/framevision-*.dist-info"):
        try:
            origin = json.loads((found / "direct_url.json").read_text())
        except (OSError, ValueError):
            continue
        if origin.get("url") == REPO.as_uri() and origin.get("dir_info", {}).get("editable"):
            return True
    return False


@contextlib.contextmanager
def _locked(path: Path):
    with path.open("w") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


if __name__ == "__main__":
    print(ensure_venv())
