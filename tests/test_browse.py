"""Tests of the episode browser, `bcz browse` (chapter 2; paper App. G), in a real headless Chromium.

One small stand-in-expert dataset and one server (a free loopback port, in a
thread) serve the whole module; Chromium is driven through selenium and
Debian's chromedriver (installed by .ci/install_chromium.sh) by
tests/browser_driver.py. Plain HTTP
requests check the status codes and messages of bad input.
"""

from __future__ import annotations

import hashlib
import http.client
import io
import os
import signal
import sqlite3
import subprocess
import sys
import time
import urllib.parse
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402
from PIL import Image, ImageSequence  # noqa: E402

from bcz_lib import browse  # noqa: E402
from bcz_lib.catalog import Catalog, EditConflictError, QueryTimeoutError, ReadOnlyQueryError  # noqa: E402
from bcz_lib.collect import collect  # noqa: E402
from bcz_lib.commands import main  # noqa: E402
from bcz_lib.episodes import read_episode  # noqa: E402

import browser_driver  # noqa: E402  (beside this file: headless Chromium through Selenium)

REPO = Path(__file__).resolve().parents[1]
TASKS = ["pick up the ceramic cup", "knock the eraser over"]


# -- fixtures -----------------------------------------------------------------------
@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """4 stand-in episodes (2 tasks x 2), 8 steps each, 32 px; returns the catalog file."""
    out = tmp_path_factory.mktemp("browse") / "demos"
    res = collect(TASKS, 2, out, expert="stand-in", max_steps=8, image_size=32, progress=False)
    return Path(res.catalog)


@pytest.fixture(scope="module")
def server(dataset: Path):
    with browse.BrowserServer(dataset) as srv:
        yield srv
    with pytest.raises(OSError):  # closed: nothing listens any more
        http.client.HTTPConnection("127.0.0.1", srv.port, timeout=2).request("GET", "/")


@pytest.fixture(scope="module")
def driver():
    """Headless Debian chromium under chromedriver; installed when missing and this is root with apt."""
    missing = browser_driver.ensure_chromium()
    if missing:
        pytest.fail(missing)
    d = browser_driver.chromium_driver()
    process = d.service.process
    yield d
    d.quit()
    assert process.wait(timeout=10) is not None  # chromedriver (and the chromium it started) are gone


def _get(server: browse.BrowserServer, path: str, headers: dict | None = None) -> tuple[int, str, bytes]:
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=30)
    try:
        conn.request("GET", path, headers=headers or {})
        r = conn.getresponse()
        return r.status, r.getheader("Content-Type") or "", r.read()
    finally:
        conn.close()


def _post(server: browse.BrowserServer, path: str, form: dict, headers: dict | None = None) -> tuple[int, str, bytes]:
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=30)
    try:
        conn.request("POST", path, urllib.parse.urlencode(form),
                     {"Content-Type": "application/x-www-form-urlencoded", **(headers or {})})
        r = conn.getresponse()
        return r.status, r.getheader("Location") or "", r.read()
    finally:
        conn.close()


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


# -- in the browser -------------------------------------------------------------------
def test_query_open_episode_and_flip_label_in_chromium(server, driver, dataset):
    from selenium.webdriver.common.by import By

    driver.get(server.url)
    box = driver.find_element(By.ID, "sql")
    box.clear()
    box.send_keys("SELECT id, task, success FROM episodes WHERE task = 'knock the eraser over' ORDER BY id")
    browser_driver.click_and_wait(driver, "run", "#results")
    rows = driver.find_elements(By.CSS_SELECTOR, "#results tbody tr")
    assert len(rows) == 2 and all("knock the eraser over" in r.text for r in rows)
    link = driver.find_element(By.CSS_SELECTOR, "#results a.episode-link")
    episode_id = int(link.text)
    link.click()
    browser_driver.wait_for(driver, "#filmstrip")
    assert driver.find_element(By.TAG_NAME, "h1").text == f"Episode {episode_id}: knock the eraser over"
    browser_driver.wait_for_images(driver)  # filmstrip, animation and signals all decoded by the browser
    widths = driver.execute_script("return Array.from(document.images).map(i => i.naturalWidth)")
    assert len(widths) == 3 and min(widths) > 100

    with Catalog(dataset) as cat:
        before = cat.get(episode_id)["success"]
    label = browser_driver.click_and_wait(driver, "flip-success", "#banner")
    assert "Saved edit" in label.text
    with Catalog(dataset) as cat:  # written to the catalog at once, logged with its old value
        assert cat.get(episode_id)["success"] == 1 - before
        assert cat.last_edit()["old_value"] == before and cat.last_edit()["field"] == "success"
    assert driver.find_element(By.ID, "label").text == ("success" if before == 0 else "failure")

    driver.find_element(By.ID, "note").send_keys("arm hides the eraser")
    browser_driver.click_and_wait(driver, "add-note", "#banner")
    browser_driver.click_and_wait(driver, "add-flag", "#banner")  # the first flag: hardware fault
    assert "flag: hardware fault" in driver.find_element(By.ID, "notes").text
    out = subprocess.run([sys.executable, "-m", "bcz_lib.commands", "db", "--catalog", str(dataset), "query",
                          f"SELECT success, notes FROM episodes WHERE id = {episode_id}"],
                         capture_output=True, text=True, timeout=60)
    assert "arm hides the eraser" in out.stdout and "flag: hardware fault" in out.stdout  # bcz db sees it
    for _ in range(3):
        browser_driver.click_and_wait(driver, "undo", "#banner")
    with Catalog(dataset) as cat:
        assert cat.get(episode_id)["success"] == before and cat.get(episode_id)["notes"] == ""
        assert cat.query("SELECT COUNT(*) FROM edits WHERE episode_id = ? AND undone = 1", (episode_id,)) == [(3,)]


def test_refused_writes_in_chromium_change_nothing(server, driver, dataset):
    from selenium.webdriver.common.by import By

    digest = _digest(dataset)
    attached = dataset.parent / "attached.db"
    for sql in ("UPDATE episodes SET success = 1", "DROP TABLE episodes", f"ATTACH DATABASE '{attached}' AS x",
                "SELECT 1; DELETE FROM episodes", "PRAGMA query_only = OFF"):
        driver.get(server.url + "?" + urllib.parse.urlencode({"sql": sql}))
        error = browser_driver.wait_for(driver, "#error")
        assert "refused, nothing was changed" in error.text, (sql, error.text)
        assert not driver.find_elements(By.ID, "results")
    assert _digest(dataset) == digest and not attached.exists()
    with Catalog(dataset) as cat:
        assert len(cat) == 4


def test_screenshots(server, driver, dataset, tmp_path):
    with Catalog(dataset) as cat:
        labels = cat.query("SELECT id, success, notes FROM episodes ORDER BY id")
    paths = browser_driver.take_screenshots(driver, server.url, tmp_path)
    assert [p.name for p in paths] == list(browser_driver.SCREENSHOTS)
    for p in paths:
        image = Image.open(p)
        assert image.width == 1280 and image.height > 600 and p.stat().st_size < 300_000
        assert len(image.convert("RGB").resize((64, 64)).getcolors(4096) or range(4097)) > 8  # not a blank page
    with Catalog(dataset) as cat:  # the flow's re-annotation was undone through the page
        assert cat.query("SELECT id, success, notes FROM episodes ORDER BY id") == labels


# -- over plain HTTP --------------------------------------------------------------------
def test_episode_pages_are_fast_and_complete(server):
    start = time.perf_counter()
    status, kind, body = _get(server, "/episode/1")
    assert status == 200 and "text/html" in kind and time.perf_counter() - start < 2.0
    page = body.decode()
    for needle in ("filmstrip.png", "play.gif", "signals.png", "replay.html", "flip-success", "detector"):
        assert needle in page
    for asset, magic in (("filmstrip.png", b"\x89PNG"), ("play.gif", b"GIF8"), ("signals.png", b"\x89PNG")):
        start = time.perf_counter()
        status, _, data = _get(server, f"/episode/1/{asset}")
        assert status == 200 and data.startswith(magic) and time.perf_counter() - start < 5.0, asset  # ~0.2 s; 1 s with matplotlib import
    start = time.perf_counter()
    status, _, data = _get(server, "/episode/1/replay.html")
    assert status == 200 and time.perf_counter() - start < 2.0
    replay = data.decode()
    assert "replay-caption" in replay and "matches the recording" in replay
    gif = Image.open(io.BytesIO(_get(server, "/episode/1/play.gif")[2]))
    with Catalog(server.app.config["BCZ_CATALOG"]) as cat:
        states = cat.get(1)["length"] + 1
    durations = [frame.info["duration"] for frame in ImageSequence.Iterator(gif)]
    assert sum(durations) == 100 * states  # every state, at 10 frames/s (Pillow merges repeated frames)


def test_search_limits_and_examples(server, dataset):
    status, _, body = _get(server, "/?" + urllib.parse.urlencode(
        {"sql": "WITH RECURSIVE r(i) AS (SELECT 1 UNION ALL SELECT i + 1 FROM r LIMIT 2000) SELECT i FROM r"}))
    assert status == 200 and b"truncated" in body and body.count(b"<tr>") == browse.ROW_LIMIT + 1
    with Catalog(dataset) as cat:
        for name, (_, sql) in browse.example_queries(cat).items():
            status, _, body = _get(server, "/?example=" + name)
            assert status == 200 and b'id="results"' in body, name
        endless = "WITH RECURSIVE r(i) AS (SELECT 1 UNION ALL SELECT i + 1 FROM r) SELECT COUNT(*) FROM r"
        start = time.perf_counter()
        result = browse.run_search(cat, endless, timeout_s=0.3)
        assert result.status == 400 and "longer than 0.3 s" in result.error and time.perf_counter() - start < 2
        with pytest.raises(QueryTimeoutError):
            cat.query(endless, timeout_s=0.1)
        assert cat.query("SELECT 1") == [(1,)]  # the progress handler is gone afterwards
    status, _, body = _get(server, "/?example=longest")
    assert b'href="/episode/' in body


@pytest.mark.parametrize("path, status, message", [
    ("/episode/abc", 400, "episode ids are positive integers"),
    ("/episode/-1", 400, "episode ids are positive integers"),
    ("/episode/999999", 404, "there is no episode 999999"),
    ("/episode/99999999999999999999999", 400, "positive integers"),
    ("/episode/abc/filmstrip.png", 400, "positive integers"),
    ("/episode/999999/replay.html", 404, "no episode 999999"),
    ("/episode/1?edit=x", 400, "edit must be a positive integer"),
    ("/episode/1?edit=999", 400, "there is no edit 999"),
    ("/?example=nope", 400, "there is no example query"),
    ("/?sql=SELEC+1", 400, "SQL error"),
    ("/?sql=SELECT+nosuchcolumn+FROM+episodes", 400, "no such column"),
    ("/?sql=+", 400, "the query is empty"),
    ("/?sql=" + "x" * 10_001, 400, "the limit is"),
    ("/nowhere", 404, "Not Found"),
    ("/episode/1/success", 405, "Method Not Allowed"),
])
def test_bad_input_gets_a_4xx_with_a_message(server, path, status, message):
    got, kind, body = _get(server, path)
    text = body.decode()
    assert got == status and "text/html" in kind and message in text.replace("&#39;", "'"), text[-600:]
    assert "Traceback" not in text


@pytest.mark.parametrize("path, form, status, message", [
    ("/episode/1/success", {"success": "7"}, 400, "success must be 0 or 1"),
    ("/episode/1/success", {}, 400, "lacks the field 'success'"),
    ("/episode/abc/success", {"success": "1"}, 400, "positive integers"),
    ("/episode/999999/success", {"success": "1"}, 404, "no episode 999999"),
    ("/episode/1/note", {"note": "   "}, 400, "must not be empty"),
    ("/episode/1/note", {"note": "x" * 501}, 400, "at most 500"),
    ("/episode/1/flag", {"flag": "bogus"}, 400, "unknown flag"),
    ("/episode/1/flag", {"flag": "hardware fault", "action": "toggle"}, 400, "'set' or 'clear'"),
    ("/undo", {"edit_id": "x"}, 400, "edit_id must be a positive integer"),
    ("/undo", {"edit_id": "999"}, 409, "is not the most recent edit"),
])
def test_bad_forms_get_a_4xx_and_change_nothing(server, dataset, path, form, status, message):
    digest = _digest(dataset)
    got, _, body = _post(server, path, form)
    assert got == status and message in body.decode().replace("&#39;", "'"), body[-600:]
    assert _digest(dataset) == digest


def test_forms_write_through_the_catalog_and_undo_checks_staleness(server, dataset):
    status, location, _ = _post(server, "/episode/2/flag", {"flag": "occluded target"})
    assert status == 303 and location.startswith("/episode/2?edit=")
    first = int(location.rsplit("=", 1)[1])
    assert _post(server, "/episode/2/flag", {"flag": "occluded target"})[1] == "/episode/2"  # already set: no edit
    status, location, _ = _post(server, "/episode/2/success", {"success": "1"})
    second = int(location.rsplit("=", 1)[1])
    with Catalog(dataset) as cat:
        assert cat.flags(2) == ["occluded target"] and cat.get(2)["success"] == 1
    assert _post(server, "/undo", {"edit_id": str(first)})[0] == 409  # not the latest: refused, nothing undone
    assert _post(server, "/undo", {"edit_id": str(second)})[1] == f"/episode/2?undone={second}"
    assert _post(server, "/episode/2/flag", {"flag": "occluded target", "action": "clear"})[0] == 303
    with Catalog(dataset) as cat:
        assert cat.flags(2) == [] and cat.get(2)["success"] == 0
        cat.undo_last_edit()
        cat.undo_last_edit()
        assert cat.get(2)["notes"] == ""
    body = _get(server, f"/episode/2?undone={second}")[2].decode()
    assert f"Undid edit {second}" in body


def test_cross_site_posts_and_foreign_host_names_are_refused(server, dataset):
    digest = _digest(dataset)
    status, _, body = _post(server, "/episode/1/success", {"success": "1"}, {"Origin": "http://evil.example"})
    assert status == 403 and b"another site" in body and _digest(dataset) == digest
    status, _, body = _get(server, "/", {"Host": f"evil.example:{server.port}"})
    assert status == 403 and b"loopback only" in body
    assert _get(server, "/", {"Host": f"localhost:{server.port}"})[0] == 200


def test_missing_and_corrupt_files_and_a_recording_without_seed(tmp_path):
    from bcz_lib.episodes import write_episode
    from test_episodes import make_episode

    with Catalog(tmp_path / "catalog.sqlite") as cat:
        for i in range(3):
            write_episode(tmp_path / "episodes" / f"{i}.npz", make_episode(t=3, seed=i))
            cat.add(tmp_path / "episodes" / f"{i}.npz")
    (tmp_path / "episodes" / "0.npz").unlink()
    (tmp_path / "episodes" / "1.npz").write_bytes(b"half an episode")
    client = browse.create_app(tmp_path).test_client()
    page = client.get("/episode/1")
    assert page.status_code == 200 and b"is missing" in page.data and b"flip-success" in page.data
    assert client.get("/episode/1/filmstrip.png").status_code == 404
    page = client.get("/episode/2")
    assert page.status_code == 200 and b"corrupt" in page.data and b'id="filmstrip"' not in page.data
    assert client.get("/episode/2/signals.png").status_code == 422
    assert client.post("/episode/2/flag", data={"flag": "hardware fault"}).status_code == 303  # still flaggable
    episode = read_episode(tmp_path / "episodes" / "2.npz")
    episode.metadata.pop("seed")
    assert "no seed" in browse.replay_html(episode)
    for make in (browse.filmstrip_png, browse.signals_png, browse.animation_gif):
        assert len(make(episode)) > 100
    with pytest.raises(FileNotFoundError):
        browse.create_app(tmp_path / "nowhere")


# -- the catalog under the browser ------------------------------------------------------
def test_catalog_read_only_connection_refuses_every_write(dataset):
    with Catalog(dataset) as cat:
        digest = _digest(dataset)
        for sql in ("UPDATE episodes SET success = 1", "DROP TABLE edits", "CREATE TEMP TABLE t(a)",
                    f"ATTACH DATABASE '{dataset.parent / 'x.db'}' AS x", "PRAGMA query_only = OFF",
                    "PRAGMA journal_mode = DELETE", "BEGIN", "SELECT 1; DELETE FROM episodes",
                    f"VACUUM INTO '{dataset.parent / 'copy.db'}'"):
            with pytest.raises(ReadOnlyQueryError):
                cat.query(sql)
        assert _digest(dataset) == digest and not (dataset.parent / "x.db").exists()
        assert not (dataset.parent / "copy.db").exists()
        assert [r[1] for r in cat.query("PRAGMA table_info(edits)")][:2] == ["edit_id", "episode_id"]
        rows = cat.query("SELECT id FROM episodes ORDER BY id", max_rows=3)
        assert rows == [(1,), (2,), (3,)] and rows.truncated
        assert not cat.query("SELECT id FROM episodes", max_rows=4).truncated
        with pytest.raises(sqlite3.OperationalError):
            cat.query("SELEC 1")


def test_catalog_notes_flags_and_guarded_undo(dataset):
    with Catalog(dataset) as cat:
        e1 = cat.add_note(3, "  the  arm\nocclud es ")
        assert cat.get(3)["notes"] == "the arm occlud es"
        e2 = cat.set_flag(3, "hardware fault")
        assert cat.set_flag(3, "hardware fault") is None and cat.flags(3) == ["hardware fault"]
        log = cat.query("SELECT field, old_value, new_value FROM edits WHERE edit_id IN (?, ?) ORDER BY edit_id",
                        (e1, e2))
        assert log == [("notes", "", "the arm occlud es"), ("notes", "the arm occlud es",
                                                            "the arm occlud es\nflag: hardware fault")]
        for bad in ("", " \n ", "x" * 501, "flag: sneaky"):
            with pytest.raises(ValueError):
                cat.add_note(3, bad)
        with pytest.raises(ValueError, match="unknown flag"):
            cat.set_flag(3, "cosmic rays")
        with pytest.raises(KeyError):
            cat.add_note(999, "nope")
        with pytest.raises(EditConflictError):
            cat.undo_last_edit(expect=e1)
        assert cat.get(3)["notes"].endswith("hardware fault")  # a refused undo changes nothing
        assert cat.undo_last_edit(expect=e2)["edit_id"] == e2
        assert cat.undo_last_edit(expect=e1)["restored"] == "" and cat.get(3)["notes"] == ""


# -- the command line ---------------------------------------------------------------------
def test_cli_serves_until_interrupted(dataset):
    proc = subprocess.Popen([sys.executable, "-m", "bcz_lib.commands", "browse", "--db", str(dataset), "--port", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert "http://127.0.0.1:" in line, line + proc.stderr.read()
        port = int(line.split("http://127.0.0.1:")[1].split("/")[0])
        conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
        conn.request("GET", "/episode/1")
        assert conn.getresponse().status == 200
        conn.close()
    finally:
        proc.send_signal(signal.SIGTERM)  # handled like Ctrl-C (SIGINT may be ignored in a background job)
        assert proc.wait(timeout=20) == 0
        assert "stopped" in proc.stdout.read()
        proc.stdout.close()
        proc.stderr.close()


def test_cli_warns_off_loopback_and_refuses_bad_arguments(dataset, server, monkeypatch, capsys, tmp_path):
    def interrupted(self) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(browse.BrowserServer, "serve_forever", interrupted)
    assert main(["browse", "--catalog", str(dataset), "--host", "0.0.0.0", "--port", "0"]) == 0
    captured = capsys.readouterr()
    assert "warning: listening on 0.0.0.0" in captured.err and "http://0.0.0.0:" in captured.out
    assert main(["browse", "--catalog", str(dataset), "--port", "0"]) == 0
    assert "warning" not in capsys.readouterr().err
    assert main(["browse", "--catalog", str(tmp_path / "nowhere"), "--port", "0"]) == 2
    assert "no catalog" in capsys.readouterr().err
    assert main(["browse", "--catalog", str(dataset), "--port", str(server.port)]) == 2  # in use
    assert "cannot listen" in capsys.readouterr().err
    assert main(["browse", "--catalog", str(dataset), "--port", "70000"]) == 2
