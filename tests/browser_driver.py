"""A real browser for ``bcz browse``: headless Chromium driven through Selenium (chapter 2; paper App. G).

The episode browser's tests (``tests/test_browse.py``) drive Debian's
``chromium`` under its ``chromedriver`` (installed by
``.ci/install_chromium.sh``; never a downloaded driver) through a search, an
episode page and its re-annotation buttons; :func:`take_screenshots` walks the
same flow and writes :data:`SCREENSHOTS`, which is how ``bcz browse
--screenshots DIR`` makes the README's pictures in ``docs/browser/``
(:mod:`bcz_lib.commands.browse` loads this file from the checkout). Selenium is
imported inside the functions, so this module imports without it and
:func:`chromium_driver` says what to install.
"""

from __future__ import annotations

import io
import os
import shutil
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from selenium.webdriver.chrome.webdriver import WebDriver

SCREENSHOTS = ("search.png", "episode.png", "reannotate.png")
CHROMIUM_ARGS: tuple[str, ...] = (
    "--headless=new", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--disable-dev-shm-usage",
    "--no-first-run", "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--hide-scrollbars")


def ensure_chromium() -> str | None:
    """For the browser tests: install Debian's chromium and chromedriver when missing and this is root with
    apt (``.ci/install_chromium.sh``); ``None`` when both are there, else the message naming the fix."""
    import subprocess

    have = lambda: bool(shutil.which("chromium") and shutil.which("chromedriver"))  # noqa: E731
    if not have() and os.geteuid() == 0 and shutil.which("apt-get"):
        subprocess.run(["bash", str(Path(__file__).resolve().parent.parent / ".ci/install_chromium.sh")], check=False)
    return None if have() else ("chromium / chromedriver are not installed: run `bash .ci/install_chromium.sh` "
                                "(or `apt-get install -y chromium chromium-driver`) and re-run the tests")


def chromium_driver(width: int = 1280, height: int = 900) -> "WebDriver":
    """Headless Debian ``chromium`` under ``chromedriver`` through selenium (never downloads a driver).

    ``RuntimeError`` naming the fix when chromium, chromedriver or selenium is missing.
    """
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    if browser is None or driver is None:
        raise RuntimeError("headless screenshots need Debian's chromium and chromium-driver: "
                           "run `bash .ci/install_chromium.sh` (as root)")
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        raise RuntimeError("headless screenshots need selenium: `pip install -e '.[dev]'`") from None
    options = webdriver.ChromeOptions()
    options.binary_location = browser
    for arg in (*CHROMIUM_ARGS, f"--window-size={int(width)},{int(height)}"):
        options.add_argument(arg)
    return webdriver.Chrome(service=Service(driver), options=options)


def wait_for(driver: "WebDriver", css: str, timeout: float = 20.0) -> Any:
    """The first element matching ``css``, once it is in the page."""
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support import expected_conditions as ec
    from selenium.webdriver.support.ui import WebDriverWait

    return WebDriverWait(driver, timeout).until(ec.presence_of_element_located((By.CSS_SELECTOR, css)))


def click_and_wait(driver: "WebDriver", element_id: str, css: str = "body", timeout: float = 20.0) -> Any:
    """Click the element ``#element_id`` (a form's button), wait for the next page, return its ``css`` element."""
    from selenium.common.exceptions import StaleElementReferenceException, WebDriverException
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    old = driver.find_element(By.TAG_NAME, "html")
    driver.find_element(By.ID, element_id).click()

    def page_replaced(_: Any) -> bool:
        # While the next page replaces the old one Chromium answers either "stale element" or, in a short
        # window, "Node with given id does not belong to the document" (seen once in CI): both mean it is gone.
        try:
            old.is_enabled()
        except StaleElementReferenceException:
            return True
        except WebDriverException as error:
            if "does not belong to the document" in str(error):
                return True
            raise
        return False

    WebDriverWait(driver, timeout).until(page_replaced)
    return wait_for(driver, css, timeout)


def wait_for_images(driver: "WebDriver", timeout: float = 20.0) -> None:
    """Wait until every image of the page is loaded and decoded."""
    from selenium.webdriver.support.ui import WebDriverWait

    WebDriverWait(driver, timeout).until(lambda d: d.execute_script(
        "return Array.from(document.images).every(i => i.complete && i.naturalWidth > 0)"))


def _set_replay_open(driver: "WebDriver", is_open: bool) -> None:
    from selenium.webdriver.common.by import By

    currently_open = driver.find_element(By.ID, "replay-box").get_attribute("open") is not None
    if currently_open != is_open:
        driver.find_element(By.ID, "show-replay").click()


def _wait_replay(driver: "WebDriver", timeout: float = 30.0) -> None:
    from selenium.webdriver.support.ui import WebDriverWait

    WebDriverWait(driver, timeout).until(lambda d: d.execute_script(
        "const f = document.getElementById('replay'); const doc = f && f.contentDocument;"
        "return !f || (doc && doc.readyState === 'complete' && doc.body && doc.body.children.length > 0)"))
    time.sleep(1.5)  # let three.js draw the first frames


def _save_small_png(driver: "WebDriver", path: Path) -> Path:
    """A screenshot as a 256-colour PNG (a third of the size of the full-colour one)."""
    from PIL import Image

    image = Image.open(io.BytesIO(driver.get_screenshot_as_png())).convert("RGB")
    image.quantize(colors=256).save(path, format="PNG", optimize=True)
    return path


def take_screenshots(driver: "WebDriver", base_url: str, out_dir: str | os.PathLike,
                     episode_id: int | None = None) -> list[Path]:
    """Drive the browser through a search, an episode and a re-annotation; write :data:`SCREENSHOTS`.

    ``episode_id``: the episode to open and re-annotate (default: the first one the
    search lists). The re-annotation (the flag "wrong label", then flipping the
    label) is undone at the end through the page's Undo button, so the catalog's
    labels end as they started (its ``edits`` log keeps the undone rows).
    """
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    base = base_url.rstrip("/")
    driver.set_window_size(1280, 820)
    driver.get(base + "/?example=longest")
    wait_for(driver, "#results a.episode-link")
    paths = [_save_small_png(driver, out / SCREENSHOTS[0])]
    driver.set_window_size(1280, 1250)
    first = driver.find_element(By.CSS_SELECTOR, "#results a.episode-link").get_attribute("href")
    driver.get(first if episode_id is None else f"{base}/episode/{int(episode_id)}")
    wait_for(driver, "#filmstrip")
    wait_for_images(driver)
    _set_replay_open(driver, True)
    _wait_replay(driver)
    paths.append(_save_small_png(driver, out / SCREENSHOTS[1]))
    _set_replay_open(driver, False)
    Select(driver.find_element(By.ID, "flag")).select_by_visible_text("wrong label")
    click_and_wait(driver, "add-flag", "#banner")
    click_and_wait(driver, "flip-success", "#banner")
    wait_for_images(driver)
    driver.set_window_size(1280, 820)
    paths.append(_save_small_png(driver, out / SCREENSHOTS[2]))
    for _ in range(2):
        click_and_wait(driver, "undo", "#banner")
    return paths
