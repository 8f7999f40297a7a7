"""The bundled sample data, installed as the package ``fv_samples`` (see pyproject.toml).

Plan IFCs and stakes of the paper's frames and a stud wall, made by ``make_samples.py``, and
simulated captures of them in ``captures/``, made by ``make_captures.py``.
"""

from importlib.resources import files

__all__ = ["sample_path"]


def sample_path(name: str):
    """The path of a bundled sample file, e.g. ``sample_path("captures/manifest.json")``."""
    return files(__name__).joinpath(name)
