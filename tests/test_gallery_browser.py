"""The gallery page in a real browser: Debian's Chromium, headless, driven by Playwright for Python.

The browser is the system one (/usr/bin/chromium, .ci/install.sh installs it), never a download;
the network is closed, so background networking, component updates, sync and QUIC are off, and
each run gets a fresh profile. Skipped, with the reason, only when chromium or playwright is absent.
"""
import base64
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest

from glvol import read_png
from glvol.gallery import GalleryServer
from test_gallery import SIZE, tiny_gallery

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
        "--disable-component-update", "--disable-sync"]


@pytest.fixture(scope="module")
def browser():
    if not Path(CHROMIUM).exists():
        pytest.skip(f"no {CHROMIUM}: apt-get install -y chromium (.ci/install.sh does)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("no playwright: pip install playwright (the test extra)")
    profile = tempfile.mkdtemp(prefix="glvol-chromium-")
    with sync_playwright() as p:
        context = p.chromium.launch_persistent_context(profile, executable_path=CHROMIUM, headless=True, args=ARGS,
                                                       accept_downloads=True, viewport={"width": 1200, "height": 900})
        yield context
        context.close()
    shutil.rmtree(profile, ignore_errors=True)


@pytest.fixture(scope="module")
def gallery(tmp_path_factory, glctx):
    return tiny_gallery(tmp_path_factory.mktemp("browser"))


@pytest.fixture(scope="module")
def server(gallery):
    with GalleryServer(gallery.directory, port=0, quiet=True).start() as s:
        yield s


@pytest.fixture
def page(browser):
    """A fresh tab that records console errors and uncaught exceptions in ``page.errors``."""
    page = browser.new_page()
    page.errors = []
    page.on("console", lambda m: page.errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: page.errors.append(str(e)))
    yield page
    page.close()


def open_served(page, server):
    page.goto(server.url)
    page.wait_for_function("[...document.images].filter(i => i.closest('#coverflow')).every(i => i.complete)")
    return page


def current_index(page) -> int:
    return int(page.get_attribute("#coverflow .item.current", "data-index"))


def test_served_page_loads_without_console_errors(page, server):
    open_served(page, server)
    page.wait_for_timeout(200)
    assert page.errors == []


def test_static_page_from_the_folder_loads_without_console_errors(page, gallery):
    page.goto((gallery.directory / "index.html").as_uri())
    page.wait_for_function("document.querySelectorAll('#coverflow img').length > 0")
    assert page.errors == []
    assert page.is_disabled("#render")  # combining needs the server


def test_every_thumbnail_is_shown(page, server, gallery):
    open_served(page, server)
    widths = page.eval_on_selector_all("#coverflow img", "imgs => imgs.map(i => i.naturalWidth)")
    assert widths == [SIZE] * len(gallery.entries)


def test_arrow_keys_move_the_cover_flow(page, server):
    open_served(page, server)
    page.focus("#coverflow")
    page.keyboard.press("ArrowRight")
    page.keyboard.press("ArrowRight")
    assert current_index(page) == 2
    page.keyboard.press("ArrowLeft")
    assert current_index(page) == 1


def test_clicking_a_thumbnail_moves_the_cover_flow_to_it(page, server):
    open_served(page, server)
    page.click("#coverflow .item[data-index='1']")
    assert current_index(page) == 1
    transform = page.eval_on_selector("#coverflow .item[data-index='1']", "f => f.style.transform")
    assert "rotateY(0deg)" in transform  # it now faces the viewer


def test_data_mountain_arrow_keys_move_between_thumbnails(page, server):
    open_served(page, server)
    page.click("#tab-mountain")
    assert page.is_visible("#mountain") and not page.is_visible("#coverflow")
    page.focus("#mountain")
    page.keyboard.press("ArrowRight")
    assert int(page.get_attribute("#plane .item.current", "data-index")) != 0


def select_two_and_render(page, server):
    open_served(page, server)
    page.focus("#coverflow")
    page.keyboard.press("Enter")
    page.keyboard.press("ArrowRight")
    page.keyboard.press("Enter")
    with page.expect_request(lambda r: r.url.endswith("/api/render") and r.method == "POST") as request:
        page.click("#render")
    page.wait_for_function("document.getElementById('result').dataset.entries !== undefined")
    return request.value


def test_combining_two_thumbnails_asks_the_server_and_shows_the_new_render(page, server, gallery):
    request = select_two_and_render(page, server)
    ids = [gallery.entries[0].id, gallery.entries[1].id]
    assert request.post_data_json["entries"] == ids
    assert page.get_attribute("#result", "data-entries") == ",".join(ids)
    assert page.get_attribute("#result", "src").startswith("data:image/png;base64,")
    assert page.eval_on_selector("#result", "i => i.naturalWidth") == 256
    assert page.errors == []


def test_export_downloads_a_scene_that_glvol_render_renders_to_the_same_image(page, server, tmp_path):
    import cv2

    from cli.main import main

    select_two_and_render(page, server)
    with page.expect_download() as download:
        page.click("#export")
    scene = tmp_path / download.value.suggested_filename
    download.value.save_as(scene)
    assert main(["render", str(scene), "-o", str(tmp_path / "exported.png")]) == 0
    raw = base64.b64decode(page.get_attribute("#result", "src").split(",", 1)[1])
    shown = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_COLOR)[..., ::-1]
    assert np.array_equal(shown, np.round(read_png(tmp_path / "exported.png") * 255).astype(np.uint8))


def test_the_page_fits_a_phone_width_without_sideways_scrolling(page, server):
    page.set_viewport_size({"width": 390, "height": 844})
    open_served(page, server)
    assert page.evaluate("document.documentElement.scrollWidth") <= 390
