"""``bcz browse``: the episode browser -- SQL search, watch and re-annotate episodes in a web page (chapter 2; App. G).

Serves :class:`bcz_lib.browse.BrowserServer` on ``127.0.0.1`` until Ctrl-C
(or ``kill PID``); another ``--host`` is allowed with a warning, as there is no
authentication. ``--screenshots DIR`` instead drives headless Chromium through
a search, an episode and a re-annotation and writes the README's pictures
(:func:`write_screenshots`, with the Selenium driver of the browser tests,
``tests/browser_driver.py``, so it runs from a checkout). Exit status 2 on a
bad catalog, host or port.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import signal
import sys
import tempfile
import threading
from pathlib import Path
from types import ModuleType

from bcz_lib.browse import DEFAULT_PORT, BrowserServer, is_loopback
from bcz_lib.catalog import Catalog, mislabelled_episodes
from bcz_lib.modes import IMAGE_SIZE
from bcz_lib.runs import repo_root


def arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``bcz browse``."""
    parser.add_argument("--catalog", "--db", dest="catalog", default=None,
                        help="catalog file, or the dataset directory holding catalog.sqlite (default data/demos)")
    parser.add_argument("--host", default="127.0.0.1",
                        help="address to listen on (default 127.0.0.1: this machine only; anything else is "
                             "reachable by others and has no authentication)")
    parser.add_argument("--port", type=int, default=DEFAULT_PORT,
                        help=f"port (default {DEFAULT_PORT}; 0 picks a free one)")
    parser.add_argument("--screenshots", metavar="DIR", default=None,
                        help="instead of serving: drive headless chromium through a search, an episode and a "
                             "re-annotation and write search.png, episode.png, reannotate.png into DIR "
                             "(on --catalog if given, else on a freshly collected demo dataset)")


def main(args: argparse.Namespace) -> int:
    """``bcz browse``: serve the episode browser until Ctrl-C (exit 2 on a bad catalog, host or port)."""
    if args.screenshots is not None:
        try:
            paths = write_screenshots(args.screenshots, args.catalog)
        except (RuntimeError, FileNotFoundError) as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        for p in paths:
            print(f"wrote {p} ({p.stat().st_size // 1024} KiB)")
        return 0
    if not 0 <= args.port <= 65535:
        print(f"error: --port must be in 0..65535, got {args.port}", file=sys.stderr)
        return 2
    try:
        server = BrowserServer(args.catalog or "data/demos", host=args.host, port=args.port, log_requests=True)
    except FileNotFoundError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # port in use, address not available
        print(f"error: cannot listen on {args.host}:{args.port}: {e.strerror or e}", file=sys.stderr)
        return 2
    if not is_loopback(args.host):
        print(f"warning: listening on {args.host}, not loopback: anyone who can reach this machine can read "
              "and re-annotate the catalog (there is no authentication)", file=sys.stderr)
    print(f"bcz browse: {server.app.config['BCZ_CATALOG']} at {server.url}  (Ctrl-C stops it)", flush=True)
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _interrupt) if main_thread else None  # `kill PID` = Ctrl-C
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)
        server.close()
    print("bcz browse: stopped", flush=True)
    return 0


# --------------------------------------------------------------------------- --screenshots
DRIVER = Path("tests") / "browser_driver.py"  # in the checkout: the tests' Selenium driver


def browser_driver() -> ModuleType:
    """The checkout's ``tests/browser_driver.py`` (headless Chromium through Selenium), loaded as a module.

    ``RuntimeError`` when this installation has no checkout beside it.
    """
    path = repo_root() / DRIVER
    if not path.is_file():
        raise RuntimeError(f"--screenshots drives Chromium with the tests' {DRIVER.as_posix()}, which is not at "
                           f"{path}: run it from a checkout of the repository")
    spec = importlib.util.spec_from_file_location("browser_driver", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def collect_demo_catalog(directory: str | os.PathLike, *, expert: str = "scripted", episodes_per_task: int = 2,
                         max_steps: int | None = None) -> Path:
    """A small seeded dataset for screenshots and trying the browser (3 tasks, some mislabelled); its catalog."""
    from bcz_lib.collect import collect

    tasks = ["pick up the ceramic cup", "knock the eraser over", "place the pepper in the ceramic bowl"]
    res = collect(tasks, episodes_per_task, directory, expert=expert, image_size=IMAGE_SIZE, seed=3, mislabel_rate=0.3,
                  max_steps=max_steps, progress=False)
    return Path(res.catalog)


def write_screenshots(out_dir: str | os.PathLike, catalog: str | os.PathLike | None = None) -> list[Path]:
    """Screenshots of the browser on ``catalog`` (default: a fresh demo dataset in a temp dir)."""
    browser = browser_driver()
    with tempfile.TemporaryDirectory(prefix="bcz-browse-") as tmp:
        if catalog is None:
            print("collecting a small demo dataset (3 tasks x 2 episodes) ...", flush=True)
            catalog = collect_demo_catalog(tmp)
        with Catalog(catalog, create=False) as cat:  # re-annotate a mislabelled one, if there is one
            wrong = mislabelled_episodes(cat)
        with BrowserServer(catalog) as server:
            driver = browser.chromium_driver()
            try:
                return browser.take_screenshots(driver, server.url, out_dir, wrong[0] if wrong else None)
            finally:
                driver.quit()


def _interrupt(_signum: int, _frame: object) -> None:
    raise KeyboardInterrupt

