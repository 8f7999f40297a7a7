"""The stake picker: the picture it shows, the page it writes, and real clicks in Chromium.

The browser tests drive the system's headless Chromium through Playwright (no browser
download): they click pixels computed from the page's own view (scale and offset), zoom with
the wheel and the buttons, use the keyboard, download the CSV and read it with the reader
``fv check --obs`` uses.
"""

from __future__ import annotations

import base64
import re

import cv2
import numpy as np
import pytest
from _chromium import CHROMIUM, require_chromium

from fv_bim.stakes import read_observations
from fv_vision.camera import Intrinsics
from fv_vision.capture import Capture
from fv_vision.errors import FvError, OutputError, StakeError
from fv_vision.picker import picker_image, write_picker

W, H = 64, 48
NAMES = ["S1", "S2", 'odd, "name" </script>']
# Chromium hands the page a click's fractional CSS position, so a pick lands where it was
# aimed to float precision; 0.05 px is the sub-pixel precision a user is promised.
TOLERANCE = 0.05


def synthetic_image() -> np.ndarray:
    """(H, W, 3) uint8: a gradient with a few bright dots, something to look at."""
    v, u = np.mgrid[0:H, 0:W]
    image = np.stack([u * 3, v * 4, np.full_like(u, 90)], -1).astype(np.uint8)
    for du, dv in ((10, 20), (40, 6), (55, 40)):
        image[dv, du] = 255
    return image


def capture(**images) -> Capture:
    cam = Intrinsics(width=W, height=H, fx=60.0, fy=60.0, ppx=W / 2, ppy=H / 2)
    depth = np.full((3, H, W), 1500, np.uint16)
    depth[:, 10:20, 30:40] = 0
    return Capture(depth, 0.001, cam, source="scan.npz", **images)


# ----------------------------------------------------------------------------- the picture


def test_the_picture_is_the_infrared_stretched_else_the_colour_else_the_shaded_depth():
    ir = np.full((2, H, W), 30, np.uint8)
    ir[0, :, W // 2 :] = 50
    ir[0, 5, 5] = 60
    colour = synthetic_image()

    infrared, kind = picker_image(capture(ir=ir, color=colour))
    assert kind == "infrared" and infrared.shape == (H, W) and infrared.dtype == np.uint8
    assert (infrared.min(), infrared.max()) == (0, 255)  # dim grey levels spread out
    assert infrared[0, -1] > infrared[0, 0]  # brighter stays brighter

    picture, kind = picker_image(capture(color=colour))
    assert kind == "color" and np.array_equal(picture, colour)

    shaded, kind = picker_image(capture())
    assert kind == "depth" and shaded.shape == (H, W, 3) and shaded.dtype == np.uint8
    assert not shaded[12:18, 32:38].any()  # no data is black
    assert shaded[30:40, 5:20].min() > 0  # the wall is drawn


def test_a_capture_is_needed_for_the_picture():
    with pytest.raises(FvError, match="expected a Capture"):
        picker_image(np.zeros((H, W), np.uint8))


# ----------------------------------------------------------------------------- the page


def embedded_png(page) -> np.ndarray:
    text = page.read_text(encoding="utf-8")
    (encoded,) = re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', text)
    pixels = cv2.imdecode(np.frombuffer(base64.b64decode(encoded), np.uint8), cv2.IMREAD_UNCHANGED)
    return pixels if pixels.ndim == 2 else cv2.cvtColor(pixels, cv2.COLOR_BGR2RGB)


@pytest.mark.parametrize("grey", [True, False])
def test_the_page_holds_the_image_exactly_and_nothing_from_outside(tmp_path, grey):
    image = synthetic_image()[..., 0] if grey else synthetic_image()
    page = write_picker(tmp_path / "pick.html", image, names=NAMES, kind="color")

    assert np.array_equal(embedded_png(page), image)
    text = page.read_text(encoding="utf-8")
    assert "http" not in text and "<link" not in text
    assert re.findall(r'src="([a-z]+):', text) == ["data"]
    assert "</script>" not in text.split('id="fv-data"')[1].split("</script>")[0]


def test_the_title_names_the_capture_and_the_image_kind(tmp_path):
    page = write_picker(
        tmp_path / "pick.html", synthetic_image(), names=NAMES, kind="depth", source="/d/a.npz"
    )
    text = page.read_text(encoding="utf-8")
    assert "<title>Pick the stakes in a.npz — depth image</title>" in text
    assert '"download": "a.obs.csv"' in text


@pytest.mark.parametrize(
    ("arguments", "error", "words"),
    [
        ({"names": []}, StakeError, "names is empty"),
        ({"names": ["S1", "S2", "S1"]}, StakeError, "'S1' appears twice"),
        ({"names": "S1"}, StakeError, "expected a list of stake names"),
        ({"names": [" S1"]}, StakeError, "without surrounding spaces"),
        ({"image": np.zeros((H, W), np.float64)}, FvError, "expected (H, W) uint8"),
        ({"image": np.zeros((H, W, 4), np.uint8)}, FvError, "expected (H, W) uint8"),
        ({"image": np.zeros((0, W), np.uint8)}, FvError, "expected (H, W) uint8"),
        ({"known": {"S9": (1, 1)}}, StakeError, "'S9' is not one of names"),
        ({"known": {"S1": (W - 0.5, 1)}}, StakeError, "inside the 64x48 image"),
        ({"known": {"S1": (1, 2, 3)}}, StakeError, "expected (u, v) pixels"),
        ({"kind": "thermal"}, FvError, "expected one of infrared, color, depth"),
    ],
)
def test_bad_arguments_are_refused_in_one_sentence(tmp_path, arguments, error, words):
    given = {"image": synthetic_image(), "names": NAMES, **arguments}
    with pytest.raises(error) as refused:
        write_picker(tmp_path / "pick.html", given.pop("image"), **given)
    message = str(refused.value)
    assert words in message and message.endswith(".") and "\n" not in message
    assert not (tmp_path / "pick.html").exists()


def test_the_page_never_lands_on_an_input_or_in_a_missing_folder(tmp_path):
    scan = tmp_path / "scan.npz"
    scan.write_bytes(b"capture")
    with pytest.raises(OutputError, match="overwrite an input"):
        write_picker(scan, synthetic_image(), names=NAMES, source=str(scan))
    assert scan.read_bytes() == b"capture"
    stakes = tmp_path / "stakes.csv"
    stakes.write_text("name,x,y,z\n")
    with pytest.raises(OutputError, match="overwrite an input"):
        write_picker(stakes, synthetic_image(), names=NAMES, inputs=[stakes])
    with pytest.raises(OutputError, match="does not exist"):
        write_picker(tmp_path / "no" / "pick.html", synthetic_image(), names=NAMES)


# ----------------------------------------------------------------------------- in Chromium


@pytest.fixture(scope="module")
def browser():
    require_chromium()
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip(
            "Playwright for Python is not installed (pip install playwright; no browser "
            "download is needed, the tests drive /usr/bin/chromium)"
        )
    with sync_playwright() as playwright:
        chromium = playwright.chromium.launch(executable_path=str(CHROMIUM), args=["--no-sandbox"])
        yield chromium
        chromium.close()


@pytest.fixture(scope="module")
def tab(browser):
    """One browser tab for every test (each new tab starts a renderer), with the script errors
    and the dialogs (accepted) of the pages loaded in it."""
    context = browser.new_context(viewport={"width": 1000, "height": 720}, accept_downloads=True)
    page = context.new_page()
    errors, dialogs = [], []
    page.on("pageerror", errors.append)

    def answer(dialog):
        dialogs.append(dialog.type)
        dialog.accept()

    page.on("dialog", answer)
    yield page, errors, dialogs
    context.close()


@pytest.fixture
def open_picker(tab, tmp_path):
    """Write a picker for the synthetic image and load it in the tab: returns the page."""
    page, errors, _dialogs = tab

    def open_(image=None, **options):
        page_file = write_picker(
            tmp_path / "pick.html",
            synthetic_image() if image is None else image,
            names=options.pop("names", NAMES),
            source=str(tmp_path / "scan.npz"),
            **options,
        )
        page.goto(page_file.as_uri())
        page.wait_for_selector("body[data-ready]")
        return page

    yield open_
    page.goto("about:blank")
    failed, errors[:] = list(errors), []
    assert not failed, f"the page's script failed: {failed}"


def at_pixel(page, u: float, v: float) -> tuple[float, float]:
    """The viewport point (CSS px) of image pixel (u, v), from the page's own view: the image's
    top-left corner (u = v = -0.5) at (x, y) on the canvas, ``scale`` CSS px per pixel."""
    box = page.locator("#view").bounding_box()
    view = page.evaluate("fvPicker.view()")
    return (
        box["x"] + view["x"] + (u + 0.5) * view["scale"],
        box["y"] + view["y"] + (v + 0.5) * view["scale"],
    )


def click_pixel(page, u: float, v: float) -> None:
    page.mouse.click(*at_pixel(page, u, v))


def wheel_in(page, u: float, v: float, notches: int) -> None:
    """Zoom in with the mouse wheel about pixel (u, v), and wait until the page has zoomed
    all the way (the page zooms by 2^(1/3) per notch of 100; a wheel event may come split)."""
    target = page.evaluate("fvPicker.view().scale") * 2 ** (notches / 3)
    page.mouse.move(*at_pixel(page, u, v))
    page.mouse.wheel(0, -100 * notches)
    page.wait_for_function(f"Math.abs(fvPicker.view().scale / {target} - 1) < 1e-9")


def choose(page, index: int) -> None:
    page.locator(".stake").nth(index).click()


def downloaded(page, tmp_path) -> dict[str, list[float]]:
    """Click "Download observations CSV" and read the file as ``fv check --obs`` does."""
    with page.expect_download() as info:
        page.get_by_role("button", name="Download observations CSV").click()
    download = info.value
    assert download.suggested_filename == "scan.obs.csv"
    path = tmp_path / download.suggested_filename
    download.save_as(path)
    observations = read_observations(path)
    assert observations.kind == "pixel"
    return {name: value.tolist() for name, value in observations.values.items()}


def test_clicks_become_the_observations_csv_at_sub_pixel_precision(open_picker, tmp_path):
    page = open_picker()
    fitted = page.evaluate("fvPicker.view().scale")
    wanted = {NAMES[0]: (10.3, 20.7), NAMES[1]: (35.27, 20.62), NAMES[2]: (-0.4, 47.45)}

    choose(page, 0)
    click_pixel(page, *wanted[NAMES[0]])
    choose(page, 1)
    page.get_by_role("button", name="Zoom in").click()
    wheel_in(page, *wanted[NAMES[1]], notches=6)
    zoomed = page.evaluate("fvPicker.view().scale")
    click_pixel(page, *wanted[NAMES[1]])
    page.get_by_role("button", name="Fit").click()
    choose(page, 2)
    click_pixel(page, *wanted[NAMES[2]])  # the corner pixel's outer half still counts

    assert zoomed > 5 * fitted
    observed = downloaded(page, tmp_path)
    assert list(observed) == NAMES
    for name, (u, v) in wanted.items():
        assert observed[name] == pytest.approx([u, v], abs=TOLERANCE), name
    assert page.locator(".stake").nth(1).locator(".uv").text_content() == "35.27, 20.62"


def test_a_pixel_drawn_on_the_canvas_is_clicked_at_its_integer_centre(open_picker, tmp_path):
    # The page's own view could be wrong in the same way as the test's arithmetic; here the
    # target is found in the rendered canvas instead: a lone bright pixel at (37, 21).
    image = np.zeros((H, W), np.uint8)
    image[21, 37] = 255
    page = open_picker(image)
    wheel_in(page, 37, 21, notches=4)
    page.mouse.move(0, 0)  # the loupe and the pointer leave the canvas alone
    box = page.locator("#view").bounding_box()
    shot = page.locator("#view").screenshot()
    grey = cv2.imdecode(np.frombuffer(shot, np.uint8), cv2.IMREAD_GRAYSCALE)
    rows, cols = np.nonzero(grey > 200)
    scale = page.evaluate("fvPicker.view().scale")
    assert abs(len(rows) - scale**2) < 4 * scale + 4  # one image pixel, scale CSS px square

    # Screenshot pixel i covers CSS [i, i + 1): the block's centre is its mean index + 0.5.
    page.mouse.click(box["x"] + cols.mean() + 0.5, box["y"] + rows.mean() + 0.5)
    assert page.evaluate("fvPicker.picks()")[NAMES[0]] == pytest.approx([37, 21], abs=TOLERANCE)


def test_a_second_click_replaces_a_pick_one_outside_is_ignored_known_ones_stay(
    open_picker, tmp_path
):
    page = open_picker(known={NAMES[2]: (5.5, 6.25), NAMES[1]: (1.0, 2.0)})
    assert page.evaluate("fvPicker.selected()") == NAMES[0]  # the first without a pixel

    click_pixel(page, 10, 10)
    click_pixel(page, 30.2, 12.6)
    page.get_by_role("button", name="Zoom out").click()
    click_pixel(page, -4, 20)  # left of the image, on the canvas
    assert "outside" in page.locator("#status").text_content()
    click_pixel(page, 20, H + 2)
    before = page.evaluate("fvPicker.view()")
    x, y = at_pixel(page, 20, 20)
    page.mouse.move(x, y)
    page.mouse.down()
    page.mouse.move(x + 60, y + 30, steps=4)
    page.mouse.up()  # a drag pans, it places nothing
    after = page.evaluate("fvPicker.view()")
    assert (after["x"] - before["x"], after["y"] - before["y"]) == pytest.approx((60, 30))
    choose(page, 1)
    page.keyboard.press("Delete")

    observed = downloaded(page, tmp_path)
    assert list(observed) == [NAMES[0], NAMES[2]]
    assert observed[NAMES[0]] == pytest.approx([30.2, 12.6], abs=TOLERANCE)
    assert observed[NAMES[2]] == pytest.approx([5.5, 6.25], abs=1e-3)


def test_the_keyboard_selects_nudges_and_clears(open_picker, tmp_path):
    page = open_picker(names=["A", "B", "C"])
    page.locator(".stake").nth(0).focus()
    page.keyboard.press("Tab")
    page.keyboard.press("Enter")
    assert page.evaluate("fvPicker.selected()") == "B"
    click_pixel(page, 20, 30)
    for _ in range(3):
        page.keyboard.press("ArrowRight")
    page.keyboard.press("Shift+ArrowUp")
    page.keyboard.press("Tab")  # the focus came back to B's name after the click
    page.keyboard.press("Enter")
    assert page.evaluate("fvPicker.selected()") == "C"
    click_pixel(page, 3, 4)
    page.keyboard.press("Backspace")
    page.keyboard.press("Shift+Tab")
    page.keyboard.press("Enter")
    page.keyboard.press("ArrowLeft")

    observed = downloaded(page, tmp_path)
    assert observed == {"B": pytest.approx([20.2, 29.0], abs=TOLERANCE)}


def test_the_page_reads_well(open_picker, tmp_path):
    page = open_picker(known={NAMES[1]: (40, 6)})
    click_pixel(page, 10, 20)
    page.mouse.move(*at_pixel(page, 55, 40))
    png = tmp_path / "picker.png"
    page.screenshot(path=str(png))

    shot = cv2.imread(str(png))
    assert shot.shape[:2] == (720, 1000) and shot.std() > 30, "the page is blank"
    texts = page.locator("body").inner_text()
    for words in ("Pick the stakes in scan.npz", "Download observations CSV", "2 of 3 placed"):
        assert words in texts
    assert "pointer: u 55.00, v 40.00" in texts


def test_leaving_with_picks_not_downloaded_asks_first(open_picker, tab, tmp_path):
    _page, _errors, dialogs = tab
    page = open_picker()
    click_pixel(page, 3, 4)
    downloaded(page, tmp_path)
    dialogs.clear()
    page = open_picker()  # leaves the page whose picks were downloaded
    assert dialogs == []
    click_pixel(page, 3, 4)
    page.goto("about:blank")
    assert dialogs == ["beforeunload"]
