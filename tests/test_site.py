"""``make site``: the executed book as a static website, opened in headless Chromium (issue 23).

One quick-mode build serves the module (:func:`bcz_lib.site.build_site`: every chapter executed once, then
rendered by Jupyter Book; two to three minutes on two busy cores), from a thread on a free loopback port, to
Debian's chromium under chromedriver (``tests/browser_driver.py``). Checked: every chapter page loads
with no script error or missing file, under its chapter's title, with the table of contents and the
previous/next links, and shows every figure its notebook has; every local link and asset of every page
resolves to a file of the site, and an anchor to an id of its page; the paper-vs-ours sections keep
their tables; each chapter that shows a meshcat scene has it in its page, and chapter 1's draws the arm
(a many-coloured canvas that changes when the arm's bodies are hidden).
"""

from __future__ import annotations

import functools
import http.server
import io
import json
import os
import threading
import urllib.parse
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from bs4 import BeautifulSoup
from PIL import Image

from bcz_lib import site

import browser_driver  # beside this file: headless Chromium through Selenium

REPO = Path(__file__).resolve().parents[1]
CHAPTERS = site.chapters()
SCENE_CALLS = ("display_inline(", "meshcat_iframe(")  # what a chapter calls to show a meshcat scene
ARM = r"link|finger"  # the Panda's bodies in a scene: body<i>_panda0_link<k>, ..._leftfinger, ..._rightfinger


def _title(source: Path) -> str:
    """The chapter's title: its first ``# `` heading."""
    return next(line[4:].strip() for line in source.read_text().splitlines() if line.startswith("# # "))


# -- fixtures -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def html(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The site, built once in quick mode (the harness's ``BCZ_QUICK=1``)."""
    assert os.environ.get("BCZ_QUICK") == "1"
    return site.build_site(tmp_path_factory.mktemp("site"))


@pytest.fixture(scope="module")
def base_url(html: Path) -> Iterator[str]:
    """The site served on a free loopback port, from a thread."""
    handler = functools.partial(_QuietHandler, directory=str(html))
    with http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler) as server:
        thread = threading.Thread(target=server.serve_forever, daemon=True)
        thread.start()
        yield f"http://127.0.0.1:{server.server_address[1]}/"
        server.shutdown()
    thread.join(timeout=10)


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args: object) -> None:
        pass


@pytest.fixture(scope="module")
def driver():
    """Headless Debian chromium under chromedriver; installed when missing and this is root with apt."""
    missing = browser_driver.ensure_chromium()
    if missing:
        pytest.fail(missing)
    d = browser_driver.chromium_driver(1280, 900)
    yield d
    d.quit()


def _page(html: Path, name: str) -> BeautifulSoup:
    return BeautifulSoup((html / name).read_text(), "html.parser")


def _load(driver, url: str) -> None:
    """Open ``url`` and wait until its images are loaded too."""
    driver.get(url)
    browser_driver.wait_for_images(driver, timeout=60)


def _file(url: str) -> str:
    """The file name a URL of the site points to (``.../01_simulator.html#`` -> ``01_simulator.html``)."""
    return urllib.parse.urlsplit(url).path.rsplit("/", 1)[-1]


def _errors(driver) -> list[str]:
    """The page's script errors and failed loads since the last call (the browser's own favicon request aside)."""
    return [e["message"] for e in driver.get_log("browser")
            if e["level"] == "SEVERE" and "favicon.ico" not in e["message"]]


# -- the pages ----------------------------------------------------------------------
def test_every_chapter_page_loads_with_its_title_navigation_and_figures(html, base_url, driver):
    from selenium.webdriver.common.by import By

    stems = [c.stem for c in CHAPTERS]
    assert (html / "index.html").exists() and f"{stems[0]}.html" in (html / "index.html").read_text()
    _errors(driver)
    for k, source in enumerate(CHAPTERS):
        _load(driver, base_url + f"{source.stem}.html")
        h1 = browser_driver.wait_for(driver, "article h1")
        title = _title(source)
        assert driver.title.startswith(title) and title in h1.text, (source.name, driver.title)
        toc = [_file(a.get_attribute("href")) for a in driver.find_elements(By.CSS_SELECTOR, "nav.bd-links a")]
        assert toc == [f"{s}.html" for s in stems], (source.name, toc)
        pager = {a.get_attribute("class").split()[0]: _file(a.get_attribute("href"))
                 for a in driver.find_elements(By.CSS_SELECTOR, "a.left-prev, a.right-next")}
        assert pager == ({"left-prev": f"{stems[k - 1]}.html"} if k else {}) | (
            {"right-next": f"{stems[k + 1]}.html"} if k + 1 < len(stems) else {}), (source.name, pager)
        notebook = json.loads((html.parent.parent / f"{source.stem}.ipynb").read_text())
        figures = sum("image/png" in o.get("data", {}) for c in notebook["cells"] for o in c.get("outputs", []))
        shown = driver.find_elements(By.CSS_SELECTOR, "div.cell_output img")
        assert len(shown) == figures, (source.name, len(shown), figures)
        assert all(img.get_property("naturalWidth") > 0 for img in shown)
        errors = _errors(driver)
        assert not errors, (source.name, errors)


def test_every_local_link_and_asset_resolves(html):
    ids: dict[Path, set[str]] = {}

    def ids_of(page: Path) -> set[str]:
        if page not in ids:
            soup = BeautifulSoup(page.read_text(), "html.parser")
            ids[page] = ({e["id"] for e in soup.find_all(id=True)}
                         | {e["name"] for e in soup.find_all("a", attrs={"name": True})})
        return ids[page]

    pages = sorted(p for p in html.rglob("*.html") if "_static" not in p.parts)
    broken, checked = [], {}
    for page in pages:
        soup = BeautifulSoup(page.read_text(), "html.parser")
        checked[page.name] = 0
        for tag, attr in (("a", "href"), ("link", "href"), ("script", "src"), ("img", "src"), ("iframe", "src")):
            for element in soup.find_all(tag, attrs={attr: True}):
                url = urllib.parse.urlsplit(element[attr])
                if url.scheme or url.netloc or not (url.path or url.fragment):
                    continue  # another site, a data: URL, or a bare "#"
                target = (page.parent / urllib.parse.unquote(url.path)).resolve() if url.path else page
                checked[page.name] += 1
                if not target.is_file():
                    broken.append(f"{page.name}: {element[attr]}")
                elif url.fragment and target.suffix == ".html" and url.fragment not in ids_of(target):
                    broken.append(f"{page.name}: {element[attr]} (no such anchor)")
    assert not broken, broken
    assert all(checked[f"{c.stem}.html"] > 30 for c in CHAPTERS), checked  # the theme's assets, the contents, ...


def test_paper_vs_ours_sections_keep_their_tables(html):
    headed = 0
    for source in CHAPTERS:
        headings = [line[5:].strip() for line in source.read_text().splitlines()
                    if line.startswith("# ## ") and "paper vs ours" in line.lower()]
        sections = [s for s in _page(html, f"{source.stem}.html").find_all("section")
                    if s.find(["h2"]) and "paper vs ours" in s.find("h2").get_text().lower()]
        assert len(sections) == len(headings), source.name
        for section in sections:
            assert section.find("table") or section.select("div.cell_output pre"), (source.name, section["id"])
        headed += bool(headings)
    assert headed >= 6  # every chapter but chapter 5, whose box is a printed table after its summary


# -- meshcat ---------------------------------------------------------------------------
def test_each_chapter_that_shows_a_meshcat_scene_has_it_in_its_page(html):
    shown = [c for c in CHAPTERS if any(call in c.read_text() for call in SCENE_CALLS)]
    assert len(shown) >= 5
    for source in CHAPTERS:
        frames = _page(html, f"{source.stem}.html").select("div.cell_output iframe[srcdoc]")
        scenes = [f for f in frames if "MeshCat.Viewer" in f["srcdoc"]]
        assert bool(scenes) == (source in shown), source.name
        assert all("<script src=" not in f["srcdoc"] for f in scenes)  # three.js inlined: nothing to fetch
        assert all(f.get_attribute_list("sandbox") == ["allow-scripts"] for f in scenes)  # viewer.inline_html


def _iframe_pixels(driver, frame) -> np.ndarray:
    driver.switch_to.default_content()
    return np.asarray(Image.open(io.BytesIO(frame.screenshot_as_png)).convert("RGB"), dtype=int)


def _in_frame(driver, frame, script: str):
    """Run ``script`` in the scene's iframe, then wait two animation frames so that three.js has drawn it."""
    driver.switch_to.default_content()
    driver.switch_to.frame(frame)
    result = driver.execute_script(script)
    driver.execute_async_script("const done = arguments[0]; requestAnimationFrame(() => requestAnimationFrame(done));")
    return result


def test_chapter_1s_meshcat_scene_draws_the_arm(base_url, driver):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    _load(driver, base_url + f"{CHAPTERS[1].stem}.html")
    frame = browser_driver.wait_for(driver, "div.cell_output iframe[srcdoc]")
    driver.execute_script("arguments[0].scrollIntoView({block: 'center'})", frame)
    driver.switch_to.frame(frame)
    WebDriverWait(driver, 60).until(lambda d: d.execute_script(
        "return typeof viewer !== 'undefined' && viewer.animator.actions.length > 0"))
    assert driver.find_elements(By.TAG_NAME, "canvas")
    _in_frame(driver, frame, "viewer.animator.pause(); viewer.animator.seek(0);")  # the first frame, held
    scene = _iframe_pixels(driver, frame)
    colours = len(np.unique(scene.reshape(-1, 3), axis=0))
    assert colours > 200, f"the scene's canvas has {colours} colours: WebGL drew nothing?"
    arm = _in_frame(driver, frame, f"""
        const root = viewer.scene_tree.find(["meshcat", "mujoco"]);
        const arm = Object.keys(root.children).filter(name => /{ARM}/.test(name));
        for (const name of arm) root.children[name].object.visible = false;
        viewer.set_dirty();
        return arm;""")
    assert len(arm) == 10, arm  # link0 to link7 and the two fingers
    without = _iframe_pixels(driver, frame)
    changed = (np.abs(scene - without).max(axis=-1) > 40).mean()
    assert changed > 0.005, f"hiding the arm changed {changed:.2%} of the scene's pixels"
    assert not _errors(driver)
