"""A page for a person to say where each plain stake is in a capture, by clicking it.

A stake with a printed marker is found in the capture by itself; a plain stake is not, so a
person says where it is. :func:`write_picker` writes one self-contained HTML page (the image
an inline PNG, its script and styles inline, nothing fetched) that shows the capture's
picture (:func:`picker_image`: the infrared frame, else the colour image, else the shaded
depth), lists the stake names, and lets the user click each stake's pixel, zoomed in for
sub-pixel precision, then download the observations CSV that ``fv check --obs`` reads
(header ``name,u,v``, pixels, the centre of the top-left pixel at (0, 0); docs/picker.md).

Example: a page for two stakes, one already placed.

    >>> import tempfile
    >>> image = np.zeros((24, 32), np.uint8)
    >>> page = write_picker(Path(tempfile.mkdtemp()) / "pick.html", image, names=["S1", "S2"],
    ...                     kind="infrared", source="scan.npz", known={"S2": (20.5, 7.25)})
    >>> text = page.read_text(encoding="utf-8")
    >>> "Pick the stakes in scan.npz" in text, "scan.obs.csv" in text, "http" in text
    (True, True, False)
"""

from __future__ import annotations

import base64
import html
import json
import math
import os
from collections.abc import Iterable, Mapping
from pathlib import Path

import cv2
import numpy as np

from .capture import Capture
from .errors import FvError, StakeError
from .filters import filter_capture
from .output import check_output_path, write_text
from .overlay import colorize_depth

__all__ = ["KINDS", "picker_image", "write_picker"]

#: What the picture shows: the left infrared frame, the colour image, or the shaded depth.
KINDS = ("infrared", "color", "depth")

# Infrared with the emitter off is dim and narrow: the 1st to the 99.5th percentile spans
# the grey levels, so a few glints do not keep the rest dark.
_IR_PERCENTILES = (1.0, 99.5)
# Direction towards the light in the camera frame (x right, y down, z forward): above left,
# from the camera's side, so faces turned up or left are lit, as on a relief map.
_LIGHT = np.array([-1.0, -1.0, -2.0]) / math.sqrt(6.0)
# The share of the depth colour kept on a face turned away from the light; shading only
# separates faces, the colour still tells near from far.
_AMBIENT = 0.35
# The share of the depth colour in a shaded depth picture, the rest white: light tones, on
# which the page's marks (bright colours outlined in black) show.
_LIGHTEN = 0.6
# Gaussian sigma, pixels, of the depth the shading's slopes are taken from.
_SMOOTH_PX = 2.0


def picker_image(capture: Capture) -> tuple[np.ndarray, str]:
    """The picture a person picks stakes on, and what it shows.

    capture : a :class:`~fv_vision.capture.Capture`; its first infrared frame is taken when it
        has one, else its colour image, else its depth, filtered
        (:func:`~fv_vision.filters.filter_capture`) and shaded.

    Returns ``(image, kind)``: ``kind`` is ``"infrared"`` with (H, W) uint8 grey, contrast
    stretched; ``"color"`` with (H, W, 3) uint8 RGB, as captured; ``"depth"`` with
    (H, W, 3) uint8 RGB, near red to far blue, lit from the upper left so that faces and
    edges show, no data black. Pixel (u, v) of the image is pixel (u, v) of the depth.

    Example:
        >>> from fv_vision.camera import Intrinsics
        >>> cam = Intrinsics(width=8, height=6, fx=8.0, fy=8.0, ppx=4.0, ppy=3.0)
        >>> depth = np.full((2, 6, 8), 1000, np.uint16)
        >>> ir = np.full((1, 6, 8), 40, np.uint8); ir[0, 2:4, 2:6] = 60
        >>> image, kind = picker_image(Capture(depth, 0.001, cam, ir=ir))
        >>> kind, image.shape, int(image.min()), int(image.max())
        ('infrared', (6, 8), 0, 255)
    """
    if not isinstance(capture, Capture):
        raise FvError(f"picker_image: capture is {type(capture).__name__}; expected a Capture.")
    if capture.ir is not None:
        return _stretch(capture.ir[0]), "infrared"
    if capture.color is not None:
        return capture.color.copy(), "color"
    return _shade(filter_capture(capture), capture.intrinsics.fx, capture.intrinsics.fy), "depth"


def _stretch(frame: np.ndarray) -> np.ndarray:
    """(H, W) uint8 with its grey levels spread over 0-255 (unchanged when it is flat)."""
    lo, hi = np.percentile(frame, _IR_PERCENTILES)
    if hi <= lo:
        return frame.copy()
    scaled = (frame.astype(np.float64) - lo) * (255.0 / (hi - lo))
    return np.clip(np.round(scaled), 0, 255).astype(np.uint8)


def _shade(depth: np.ndarray, fx: float, fy: float) -> np.ndarray:
    """The depth in light colours (H, W, 3) uint8, darker where a face turns from the light.

    A pixel spans z / fx metres across at depth z, so ``dz/du * fx / z`` is the slope of the
    surface along x; the normal towards the camera is (slope x, slope y, -1) (perspective
    ignored: this is for the eye). The slopes are taken from the depth smoothed over a few
    pixels, or the sensor's noise would speckle every face. No data stays black; pixels
    beside it keep their colour unshaded.
    """
    valid = np.isfinite(depth)
    rgb = _LIGHTEN * colorize_depth(depth) + (1.0 - _LIGHTEN) * 255.0
    rgb[~valid] = 0.0
    smooth = _smooth(depth, valid)
    with np.errstate(invalid="ignore", divide="ignore"):
        d_row, d_col = np.gradient(smooth)
        normal = np.stack([d_col * fx / smooth, d_row * fy / smooth, -np.ones_like(depth)], -1)
        lit = (normal @ _LIGHT) / np.linalg.norm(normal, axis=-1)
    light = np.where(np.isfinite(lit), _AMBIENT + (1.0 - _AMBIENT) * np.clip(lit, 0.0, 1.0), 1.0)
    return np.round(rgb * light[..., None]).astype(np.uint8)


def _smooth(depth: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """``depth`` averaged over the data around each pixel (a Gaussian), NaN where none."""
    weight = cv2.GaussianBlur(valid.astype(np.float64), (0, 0), _SMOOTH_PX)
    summed = cv2.GaussianBlur(np.where(valid, depth, 0.0), (0, 0), _SMOOTH_PX)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(valid, summed / weight, np.nan)


def write_picker(
    path: str | os.PathLike,
    image: np.ndarray,
    *,
    names: Iterable[str],
    kind: str | None = None,
    source: str | os.PathLike = "",
    title: str | None = None,
    known: Mapping[str, tuple[float, float]] | None = None,
    inputs: Iterable = (),
) -> Path:
    """Write the stake picker for ``image`` to ``path``: one HTML file with nothing outside it.

    image : (H, W) uint8 grey or (H, W, 3) uint8 RGB, pixel-aligned with the depth
        (:func:`picker_image`). Not changed; embedded exactly, as a PNG.
    names : the stakes to pick (the stakes CSV's names), in the order listed; each a
        non-empty string without surrounding spaces, none twice.
    kind : what the image shows, one of :data:`KINDS`, for the title; None leaves it out.
    source : the capture (a path), shown in the title; the page never overwrites it, and its
        CSV downloads as ``<capture stem>.obs.csv`` (``observations.csv`` without a source).
    title : the page's title; default "Pick the stakes in <capture name> — <kind> image".
    known : stake name → (u, v) pixels placed before the user starts (markers already found,
        an earlier pick), shown and editable; each a name of ``names``, inside the image.
    inputs : the run's other input files (the stakes CSV), which ``path`` must not be.

    The page lists the names (click one, or Tab to it and Enter, to select it); a click on
    the image places the selected stake at the clicked point in image pixels, the centre of
    the top-left pixel at (0, 0), so that pixel spans [-0.5, 0.5) in u and v. The mouse wheel
    and the +/− buttons zoom, a drag pans, a loupe magnifies the pixels under the pointer,
    arrow keys nudge the selected pick by 0.1 px (1 px with Shift), Delete clears it; clicks
    outside the image are ignored with a message. "Download observations CSV" saves
    ``name,u,v`` with three decimals for every placed stake, in the order of ``names``.

    Returns ``path`` as a Path, written atomically (:mod:`fv_vision.output`). Raises
    :class:`~fv_vision.errors.OutputError` for a path that cannot be written (no folder, the
    capture or another input), :class:`~fv_vision.errors.StakeError` for bad names or known pixels and
    :class:`~fv_vision.errors.FvError` for an image of the wrong kind or other arguments.
    """
    if not isinstance(source, str | os.PathLike) or not (title is None or isinstance(title, str)):
        raise FvError("write_picker: source must be a path or text, and title text or None.")
    source = os.fspath(source)
    inputs = (*((source,) if source else ()), *inputs)
    out = check_output_path(path, inputs=inputs)
    image = _check_image(image)
    names = _check_names(names)
    known = _check_known(known, names, image.shape[:2])
    if kind is not None and kind not in KINDS:
        raise FvError(f"write_picker: kind is {kind!r}; expected one of {', '.join(KINDS)}.")
    page = _page(image, names, known, kind=kind, source=source, title=title)
    return write_text(out, page, inputs=inputs)


def _check_image(image: np.ndarray) -> np.ndarray:
    shape = getattr(image, "shape", None)
    if (
        not isinstance(image, np.ndarray)
        or image.dtype != np.uint8
        or not (image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 3))
        or min(image.shape[:2], default=0) < 1
    ):
        got = getattr(image, "dtype", type(image).__name__)
        raise FvError(
            f"write_picker: image is {got} {shape or ''}; expected (H, W) uint8 grey or "
            "(H, W, 3) uint8 RGB."
        )
    return image


def _check_names(names: Iterable[str]) -> list[str]:
    if isinstance(names, str) or not isinstance(names, Iterable):
        raise StakeError(
            f"write_picker: names is {type(names).__name__}; expected a list of stake names."
        )
    names = list(names)
    if not names:
        raise StakeError("write_picker: names is empty; expected the stakes to pick.")
    seen: set[str] = set()
    for name in names:
        if not isinstance(name, str) or not name.strip() or name != name.strip():
            raise StakeError(
                f"write_picker: stake name {name!r}; expected a non-empty name without "
                "surrounding spaces, as the stakes CSV gives it."
            )
        if name in seen:
            raise StakeError(f"write_picker: stake {name!r} appears twice in names.")
        seen.add(name)
    return names


def _check_known(
    known: Mapping[str, tuple[float, float]] | None, names: list[str], shape: tuple[int, int]
) -> dict[str, list[float]]:
    """``known`` as name → [u, v] floats, checked against ``names`` and the image."""
    if known is None:
        return {}
    if not isinstance(known, Mapping):
        raise StakeError(
            f"write_picker: known is {type(known).__name__}; expected stake name → (u, v)."
        )
    height, width = shape
    checked = {}
    for name, pixel in known.items():
        if name not in names:
            raise StakeError(f"write_picker: known stake {name!r} is not one of names.")
        try:
            u, v = (float(c) for c in np.asarray(pixel, np.float64).reshape(2))
        except (TypeError, ValueError):
            u = v = math.nan
        if not (-0.5 <= u < width - 0.5 and -0.5 <= v < height - 0.5):
            raise StakeError(
                f"write_picker: known stake {name!r} is at {pixel!r}; expected (u, v) pixels "
                f"inside the {width}x{height} image."
            )
        checked[name] = [u, v]
    return checked


def _png_base64(image: np.ndarray) -> str:
    """The image as a lossless PNG, base64 text; RGB is stored as RGB."""
    pixels = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    ok, encoded = cv2.imencode(".png", pixels)
    if not ok:
        raise FvError("write_picker: the image could not be encoded as PNG.")
    return base64.b64encode(encoded.tobytes()).decode("ascii")


def _page(image, names, known, *, kind, source, title) -> str:
    height, width = image.shape[:2]
    label = Path(source).name if source else ""
    if title is None:
        title = "Pick the stakes" + (f" in {label}" if label else "")
        title += f" — {kind} image" if kind else ""
    data = {
        "names": names,
        "known": known,
        "width": width,
        "height": height,
        "download": f"{Path(source).stem}.obs.csv" if label else "observations.csv",
    }
    # "<" escaped keeps "</script>" in a stake name from ending the data block.
    data_json = json.dumps(data, ensure_ascii=False).replace("<", "\\u003c")
    about = f"{kind} image, " if kind else ""
    facts = f"{about}{width} × {height} px, {len(names)} stake{'s' * (len(names) != 1)}"
    where = f"Capture <code>{html.escape(source)}</code> · " if source else ""
    return _PAGE.format(
        title=html.escape(title),
        facts=f"{where}{html.escape(facts)}",
        png=_png_base64(image),
        data=data_json,
        style=_STYLE,
        script=_SCRIPT,
    )


_PAGE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{title}</title>
<style>{style}</style>
</head>
<body>
<header>
  <h1>{title}</h1>
  <p class="facts">{facts}</p>
  <ol class="how">
    <li><b>Choose a stake</b> in the list: click its name, or Tab to it and press Enter.</li>
    <li><b>Click its centre</b> in the image. Zoom with the mouse wheel or + / −, drag to pan;
      the loupe shows the pixels under the pointer. Click again to move the pick, arrow keys
      nudge it by 0.1 px (Shift: 1 px), Delete clears it.</li>
    <li><b>Download observations CSV</b> and give it to <code>fv check --obs</code>.</li>
  </ol>
</header>
<main>
  <aside>
    <h2>Stakes <span id="count"></span></h2>
    <ol id="stakes"></ol>
    <p class="legend"><span class="key selected"></span>selected
      <span class="key picked"></span>picked <span class="key given"></span>given</p>
    <canvas id="loupe" width="200" height="200" aria-label="Loupe"></canvas>
    <p id="readout">Point at the image.</p>
    <button id="download" class="primary">Download observations CSV</button>
    <p id="status" role="status" aria-live="polite"></p>
  </aside>
  <section class="viewer">
    <div class="toolbar">
      <button id="zoom-out" title="Zoom out (−)" aria-label="Zoom out">−</button>
      <span id="zoom"></span>
      <button id="zoom-in" title="Zoom in (+)" aria-label="Zoom in">+</button>
      <button id="fit" title="Fit the image (0)">Fit</button>
      <button id="clear" title="Clear the selected stake's pick (Delete)">Clear pick</button>
      <span class="hint">wheel: zoom · drag: pan · arrows: nudge 0.1 px</span>
    </div>
    <div id="stage"><canvas id="view" aria-label="The capture's image"></canvas></div>
  </section>
</main>
<img id="picture" alt="" hidden src="data:image/png;base64,{png}">
<script id="fv-data" type="application/json">{data}</script>
<script>{script}</script>
</body>
</html>
"""

_STYLE = """
* { box-sizing: border-box; }
html, body { margin: 0; height: 100%; }
body { font: 14px/1.4 system-ui, -apple-system, "Segoe UI", sans-serif; color: #1f2328;
  background: #f6f8fa; display: flex; flex-direction: column; }
header { padding: 10px 18px 6px; background: #fff; border-bottom: 1px solid #d0d7de; }
h1 { font-size: 19px; margin: 0 0 2px; }
h2 { font-size: 15px; margin: 0 0 6px; }
.facts { margin: 0; color: #57606a; }
.how { margin: 6px 0 0; padding-left: 20px; color: #32383f; }
.how li { margin: 1px 0; }
code { font: 12.5px ui-monospace, SFMono-Regular, Menlo, monospace; }
main { flex: 1; display: flex; min-height: 0; }
aside { width: 276px; flex: none; padding: 12px; overflow-y: auto; background: #fff;
  border-right: 1px solid #d0d7de; display: flex; flex-direction: column; gap: 8px; }
#stakes { list-style: none; margin: 0; padding: 0; display: flex; flex-direction: column;
  gap: 3px; }
.stake { width: 100%; display: flex; justify-content: space-between; gap: 8px;
  padding: 5px 8px; border: 1px solid #d0d7de; border-radius: 6px; background: #f6f8fa;
  font: inherit; cursor: pointer; text-align: left; }
.stake .name { font-weight: 600; overflow-wrap: anywhere; }
.stake .uv { font: 12.5px ui-monospace, SFMono-Regular, Menlo, monospace; color: #57606a;
  white-space: nowrap; }
.stake.is-picked { border-left: 5px solid #0fb5ce; }
.stake.is-given { border-left: 5px solid #e0529c; }
.stake[aria-pressed="true"] { background: #fff8c5; border-color: #d4a72c;
  box-shadow: inset 0 0 0 1px #d4a72c; }
.stake:focus-visible, button:focus-visible { outline: 2px solid #0969da; outline-offset: 1px; }
.legend { margin: 0; color: #57606a; font-size: 12.5px; }
.key { display: inline-block; width: 10px; height: 10px; border-radius: 50%;
  margin: 0 3px 0 6px; vertical-align: -1px; }
.key.selected { background: #ffd43b; margin-left: 0; }
.key.picked { background: #0fb5ce; }
.key.given { background: #e0529c; }
#loupe { width: 200px; height: 200px; border: 1px solid #57606a; border-radius: 4px;
  background: #2b2f36; image-rendering: pixelated; align-self: center; }
#readout { margin: 0; text-align: center;
  font: 12.5px ui-monospace, SFMono-Regular, Menlo, monospace; }
button { font: inherit; padding: 4px 10px; border: 1px solid #d0d7de; border-radius: 6px;
  background: #f6f8fa; cursor: pointer; }
button:hover { background: #eaeef2; }
button.primary { background: #1f883d; border-color: #1a7f37; color: #fff; font-weight: 600;
  padding: 7px 10px; }
button.primary:hover { background: #1a7f37; }
#status { margin: 0; min-height: 2.8em; color: #1f2328; }
#status.warn { color: #9a3412; font-weight: 600; }
.viewer { flex: 1; display: flex; flex-direction: column; min-width: 0; }
.toolbar { display: flex; align-items: center; gap: 6px; padding: 6px 10px;
  background: #fff; border-bottom: 1px solid #d0d7de; }
#zoom { min-width: 64px; text-align: center; font-variant-numeric: tabular-nums; }
.hint { margin-left: auto; color: #57606a; font-size: 12.5px; }
#stage { flex: 1; position: relative; min-height: 0; background: #2b2f36; overflow: hidden; }
#view { position: absolute; inset: 0; width: 100%; height: 100%; cursor: crosshair;
  touch-action: none; }
"""

_SCRIPT = r"""
"use strict";
(() => {
  const data = JSON.parse(document.getElementById("fv-data").textContent);
  const W = data.width, H = data.height, names = data.names;
  const picture = document.getElementById("picture");
  const canvas = document.getElementById("view"), ctx = canvas.getContext("2d");
  const loupe = document.getElementById("loupe"), lctx = loupe.getContext("2d");
  const stage = document.getElementById("stage");
  const list = document.getElementById("stakes");
  const status = document.getElementById("status");
  const COLORS = { selected: "#ffd43b", picked: "#0fb5ce", given: "#e0529c" };
  const MAX_SCALE = 96, DRAG = 4, LOUPE = 200, GRID = 12;

  // name -> {u, v, given}: u, v in image pixels, the top-left pixel's centre at (0, 0).
  const picks = new Map();
  for (const [name, uv] of Object.entries(data.known)) {
    picks.set(name, { u: uv[0], v: uv[1], given: true });
  }
  let selected = Math.max(0, names.findIndex((name) => !picks.has(name)));
  // scale: CSS pixels per image pixel; x, y: where the image's top-left corner (the edge of
  // its first pixel, u = v = -0.5) is on the canvas, CSS pixels.
  const view = { scale: 1, x: 0, y: 0 };
  let fitted = true, hover = null, press = null, saved = true;
  let size = { w: 1, h: 1 }, minScale = 0.1;

  const toImage = (x, y) => ({ u: (x - view.x) / view.scale - 0.5,
                               v: (y - view.y) / view.scale - 0.5 });
  const toCanvas = (u, v) => ({ x: view.x + (u + 0.5) * view.scale,
                                y: view.y + (v + 0.5) * view.scale });
  const inside = (p) => p.u >= -0.5 && p.u < W - 0.5 && p.v >= -0.5 && p.v < H - 0.5;
  const fmt = (value) => value.toFixed(2);
  const local = (event) => {
    const box = canvas.getBoundingClientRect();
    return { x: event.clientX - box.left, y: event.clientY - box.top };
  };

  function say(text, warn = false) {
    status.textContent = text;
    status.className = warn ? "warn" : "";
  }

  function buildList() {
    names.forEach((name, index) => {
      const item = document.createElement("li");
      const button = document.createElement("button");
      button.className = "stake";
      button.dataset.index = String(index);
      const label = document.createElement("span");
      label.className = "name";
      label.textContent = name;
      const uv = document.createElement("span");
      uv.className = "uv";
      button.append(label, uv);
      button.addEventListener("click", () => select(index));
      item.append(button);
      list.append(item);
    });
  }

  function refreshList() {
    list.querySelectorAll(".stake").forEach((button, index) => {
      const pick = picks.get(names[index]);
      button.setAttribute("aria-pressed", String(index === selected));
      button.classList.toggle("is-picked", Boolean(pick) && !pick.given);
      button.classList.toggle("is-given", Boolean(pick) && pick.given);
      button.querySelector(".uv").textContent = pick ? `${fmt(pick.u)}, ${fmt(pick.v)}` : "—";
    });
    document.getElementById("count").textContent = `(${picks.size} of ${names.length} placed)`;
    document.getElementById("zoom").textContent = `${Math.round(view.scale * 100)} %`;
  }

  function select(index) {
    selected = index;
    const name = names[index], pick = picks.get(name);
    if (pick) {
      const at = toCanvas(pick.u, pick.v);
      if (at.x < 0 || at.y < 0 || at.x > size.w || at.y > size.h) {
        view.x += size.w / 2 - at.x;
        view.y += size.h / 2 - at.y;
        fitted = false;
      }
      say(`${name} is at u ${fmt(pick.u)}, v ${fmt(pick.v)}; click to move it.`);
    } else {
      say(`Click ${name} in the image.`);
    }
    update();
  }

  function place(name, u, v) {
    picks.set(name, { u, v, given: false });
    saved = false;
  }

  function pickAt(point) {
    const p = toImage(point.x, point.y), name = names[selected];
    if (!inside(p)) {
      say(`That click is outside the ${W} × ${H} image; nothing was placed.`, true);
      return;
    }
    place(name, p.u, p.v);
    say(`${name} placed at u ${fmt(p.u)}, v ${fmt(p.v)}. Tab, Enter: the next stake.`);
    list.querySelectorAll(".stake")[selected].focus({ preventScroll: true });
    update();
  }

  function clearPick() {
    const name = names[selected];
    if (picks.delete(name)) {
      saved = false;
      say(`${name} cleared.`);
      update();
    }
  }

  function nudge(du, dv) {
    const name = names[selected], pick = picks.get(name);
    if (!pick) return;
    const u = Math.min(Math.max(pick.u + du, -0.5), W - 0.5 - 1e-6);
    const v = Math.min(Math.max(pick.v + dv, -0.5), H - 0.5 - 1e-6);
    place(name, u, v);
    say(`${name} at u ${fmt(u)}, v ${fmt(v)}.`);
    update();
  }

  function fit() {
    const scale = 0.96 * Math.min(size.w / W, size.h / H);
    view.scale = scale;
    view.x = (size.w - W * scale) / 2;
    view.y = (size.h - H * scale) / 2;
    minScale = Math.min(scale / 4, 1);
    fitted = true;
    update();
  }

  function zoomAt(x, y, factor) {
    const scale = Math.min(Math.max(view.scale * factor, minScale), MAX_SCALE);
    view.x = x - (x - view.x) * (scale / view.scale);
    view.y = y - (y - view.y) * (scale / view.scale);
    view.scale = scale;
    fitted = false;
    update();
  }

  function resize() {
    const dpr = window.devicePixelRatio || 1;
    size = { w: stage.clientWidth || 1, h: stage.clientHeight || 1 };
    canvas.width = Math.round(size.w * dpr);
    canvas.height = Math.round(size.h * dpr);
    loupe.width = loupe.height = Math.round(LOUPE * dpr);
    if (fitted) fit(); else update();
  }

  function drawMark(context, x, y, name, color, big) {
    const gap = big ? 5 : 4, arm = big ? 14 : 10;
    context.lineCap = "round";
    for (const [width, stroke] of [[4, "rgba(0,0,0,0.75)"], [big ? 2 : 1.5, color]]) {
      context.lineWidth = width;
      context.strokeStyle = stroke;
      context.beginPath();
      for (const [dx, dy] of [[1, 0], [-1, 0], [0, 1], [0, -1]]) {
        context.moveTo(x + dx * gap, y + dy * gap);
        context.lineTo(x + dx * arm, y + dy * arm);
      }
      context.stroke();
    }
    if (!name) return;
    context.font = `${big ? "bold " : ""}12px system-ui, sans-serif`;
    const width = context.measureText(name).width;
    context.fillStyle = "rgba(0,0,0,0.7)";
    context.fillRect(x + arm - 2, y - arm - 15, width + 8, 17);
    context.fillStyle = color;
    context.fillText(name, x + arm + 2, y - arm - 2);
  }

  function markColor(name) {
    if (name === names[selected]) return COLORS.selected;
    return picks.get(name).given ? COLORS.given : COLORS.picked;
  }

  function drawGrid(context, toX, toY, u0, u1, v0, v1, x1, y1) {
    context.strokeStyle = "rgba(255,255,255,0.16)";
    context.lineWidth = 1;
    context.beginPath();
    for (let u = Math.max(0, Math.floor(u0)); u <= Math.min(W, Math.ceil(u1)); u++) {
      const x = Math.round(toX(u)) + 0.5;
      context.moveTo(x, Math.max(0, toY(0))); context.lineTo(x, Math.min(y1, toY(H)));
    }
    for (let v = Math.max(0, Math.floor(v0)); v <= Math.min(H, Math.ceil(v1)); v++) {
      const y = Math.round(toY(v)) + 0.5;
      context.moveTo(Math.max(0, toX(0)), y); context.lineTo(Math.min(x1, toX(W)), y);
    }
    context.stroke();
  }

  function drawView() {
    const dpr = canvas.width / size.w;
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.fillStyle = "#2b2f36";
    ctx.fillRect(0, 0, size.w, size.h);
    ctx.imageSmoothingEnabled = view.scale < 1;
    ctx.drawImage(picture, view.x, view.y, W * view.scale, H * view.scale);
    ctx.strokeStyle = "rgba(255,255,255,0.35)";
    ctx.lineWidth = 1;
    ctx.strokeRect(view.x - 0.5, view.y - 0.5, W * view.scale + 1, H * view.scale + 1);
    if (view.scale >= GRID) {
      // Pixel edges (texel coordinates: pixel u spans [u, u + 1)), to judge sub-pixels by.
      const a = toImage(0, 0), b = toImage(size.w, size.h);
      drawGrid(ctx, (t) => view.x + t * view.scale, (t) => view.y + t * view.scale,
               a.u, b.u + 1, a.v, b.v + 1, size.w, size.h);
    }
    for (const name of names) {
      const pick = picks.get(name);
      if (!pick || name === names[selected]) continue;
      const at = toCanvas(pick.u, pick.v);
      drawMark(ctx, at.x, at.y, name, markColor(name), false);
    }
    const current = picks.get(names[selected]);
    if (current) {
      const at = toCanvas(current.u, current.v);
      drawMark(ctx, at.x, at.y, names[selected], COLORS.selected, true);
    }
  }

  function drawLoupe() {
    const dpr = loupe.width / LOUPE;
    lctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    lctx.fillStyle = "#2b2f36";
    lctx.fillRect(0, 0, LOUPE, LOUPE);
    const readout = document.getElementById("readout");
    const current = picks.get(names[selected]);
    const centre = hover || current;
    if (!centre) {
      readout.textContent = "Point at the image.";
      return;
    }
    // Four times the view, but always pixels big enough to aim inside and never so big
    // that fewer than four of them show.
    const scale = Math.min(Math.max(4 * view.scale, 10), LOUPE / 4);
    const left = centre.u + 0.5 - LOUPE / 2 / scale, top = centre.v + 0.5 - LOUPE / 2 / scale;
    const toX = (t) => (t - left) * scale, toY = (t) => (t - top) * scale;
    lctx.imageSmoothingEnabled = false;
    lctx.drawImage(picture, toX(0), toY(0), W * scale, H * scale);
    drawGrid(lctx, toX, toY, left, left + LOUPE / scale, top, top + LOUPE / scale,
             LOUPE, LOUPE);
    for (const name of names) {
      const pick = picks.get(name);
      if (pick) drawMark(lctx, toX(pick.u + 0.5), toY(pick.v + 0.5), "", markColor(name),
                         name === names[selected]);
    }
    if (hover) drawMark(lctx, LOUPE / 2, LOUPE / 2, "", "#ffffff", false);
    const what = hover ? "pointer" : names[selected];
    readout.textContent = `${what}: u ${fmt(centre.u)}, v ${fmt(centre.v)}`;
  }

  function update() {
    refreshList();
    drawView();
    drawLoupe();
  }

  function csvCell(text) {
    return /[",\r\n]/.test(text) ? `"${text.replace(/"/g, '""')}"` : text;
  }

  function download() {
    const placed = names.filter((name) => picks.has(name));
    if (!placed.length) {
      say("Place at least one stake first: the CSV would have no rows.", true);
      return;
    }
    const rows = ["name,u,v"];
    for (const name of placed) {
      const pick = picks.get(name);
      rows.push(`${csvCell(name)},${pick.u.toFixed(3)},${pick.v.toFixed(3)}`);
    }
    const blob = new Blob([rows.join("\n") + "\n"], { type: "text/csv" });
    const link = document.createElement("a");
    link.href = URL.createObjectURL(blob);
    link.download = data.download;
    document.body.append(link);
    link.click();
    link.remove();
    setTimeout(() => URL.revokeObjectURL(link.href), 10000);
    saved = true;
    const missing = names.filter((name) => !picks.has(name));
    say(`Saved ${placed.length} of ${names.length} stakes as ${data.download}` +
        (missing.length ? ` (not placed: ${missing.join(", ")}).` : "."), missing.length > 0);
  }

  canvas.addEventListener("pointerdown", (event) => {
    canvas.setPointerCapture(event.pointerId);
    const at = local(event);
    press = { ...at, x0: view.x, y0: view.y, button: event.button, moved: false };
  });
  canvas.addEventListener("pointermove", (event) => {
    const at = local(event);
    if (press) {
      press.moved ||= Math.hypot(at.x - press.x, at.y - press.y) > DRAG || press.button !== 0;
      if (press.moved) {
        view.x = press.x0 + at.x - press.x;
        view.y = press.y0 + at.y - press.y;
        fitted = false;
      }
    }
    const p = toImage(at.x, at.y);
    hover = inside(p) ? p : null;
    if (press && press.moved) drawView();
    drawLoupe();
  });
  canvas.addEventListener("pointerup", (event) => {
    const at = local(event);
    if (press && !press.moved && press.button === 0) pickAt(at);
    press = null;
  });
  canvas.addEventListener("pointerleave", () => { hover = null; drawLoupe(); });
  canvas.addEventListener("contextmenu", (event) => event.preventDefault());
  canvas.addEventListener("wheel", (event) => {
    event.preventDefault();
    const lines = event.deltaMode === 1 ? 16 : event.deltaMode === 2 ? size.h : 1;
    const at = local(event);
    zoomAt(at.x, at.y, Math.pow(2, (-event.deltaY * lines) / 300));
  }, { passive: false });

  document.addEventListener("keydown", (event) => {
    if (event.ctrlKey || event.metaKey || event.altKey) return;
    const step = event.shiftKey ? 1 : 0.1;
    const keys = {
      Delete: clearPick, Backspace: clearPick,
      "+": () => zoomAt(size.w / 2, size.h / 2, 1.5),
      "=": () => zoomAt(size.w / 2, size.h / 2, 1.5),
      "-": () => zoomAt(size.w / 2, size.h / 2, 1 / 1.5),
      "0": fit,
      ArrowLeft: () => nudge(-step, 0), ArrowRight: () => nudge(step, 0),
      ArrowUp: () => nudge(0, -step), ArrowDown: () => nudge(0, step),
    };
    if (keys[event.key]) {
      event.preventDefault();
      keys[event.key]();
    }
  });
  document.getElementById("zoom-in").addEventListener("click",
    () => zoomAt(size.w / 2, size.h / 2, 1.5));
  document.getElementById("zoom-out").addEventListener("click",
    () => zoomAt(size.w / 2, size.h / 2, 1 / 1.5));
  document.getElementById("fit").addEventListener("click", fit);
  document.getElementById("clear").addEventListener("click", clearPick);
  document.getElementById("download").addEventListener("click", download);
  window.addEventListener("beforeunload", (event) => {
    if (saved) return;
    event.preventDefault();
    event.returnValue = "";  // older browsers ask only when this is set
  });

  // For scripts and tests: the view (scale, x, y as above) and the picks, read-only copies.
  window.fvPicker = {
    width: W, height: H,
    view: () => ({ ...view }),
    picks: () => Object.fromEntries([...picks].map(([name, p]) => [name, [p.u, p.v]])),
    selected: () => names[selected],
  };

  buildList();
  picture.decode().then(() => {
    new ResizeObserver(resize).observe(stage);
    resize();
    select(selected);
    document.body.dataset.ready = "true";
  });
})();
"""
