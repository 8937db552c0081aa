"""``bcz browse``: the episode browser -- search, watch and re-annotate demonstrations (chapter 2; paper App. G).

BC-Z's operators had "a data browsing and reannotation web interface": episodes
searchable via SQL, their metadata editable in place (App. G). This module is
that interface for the book's catalog (:mod:`bcz_lib.catalog`), a small Flask
application served on ``127.0.0.1`` only (another ``--host`` must be asked for
and prints a warning: there is no authentication).

Pages:

* ``/`` -- **search**: one SQL statement over the catalog (tables ``episodes``
  and ``edits``), run on the catalog's read-only connection with a row limit
  (:data:`~bcz_lib.catalog_search.ROW_LIMIT`) and a time limit
  (:data:`~bcz_lib.catalog_search.TIME_LIMIT_S`, an SQLite progress handler). Writes (``UPDATE``, ``DROP``, ``ATTACH``, ``PRAGMA`` settings,
  several ``;``-separated statements) are refused and change nothing; any error
  is shown on the page (HTTP 400 / 403), never a traceback. Saved example
  queries (``/?example=NAME``, :func:`~bcz_lib.catalog_search.example_queries`). Every ``id`` /
  ``episode_id`` cell links to its episode.
* ``/episode/<id>`` -- **watch and re-annotate**: the catalog row and the file's
  metadata (including the simulator's success detector verdict), a filmstrip
  of the head camera (``filmstrip.png``) and the whole episode as an animation
  (``play.gif``, 10 frames/s), the commanded actions (delta XYZ, delta
  axis-angle, gripper closure) with the measured gripper closure and the
  steps where a person took over from the policy (``signals.png``, matplotlib
  Agg), and a meshcat replay (``replay.html``, loaded when its box is opened;
  the page remembers the choice). These are made from the episode file alone,
  once per file version (re-annotation never changes the file), and
  revalidated by ETag. A missing or corrupt file still shows the catalog row
  and the forms, with the problem in place of the pictures. Forms (POST) flip the success label, add a note, set or
  clear a flag (:data:`~bcz_lib.catalog.FLAGS`), and undo the catalog's most
  recent edit. Every write goes through :class:`~bcz_lib.catalog.Catalog`'s
  parameterised, transactional edit methods, is logged in ``edits`` with its
  time and old value, and is visible to ``bcz db query`` at once.

The search is :mod:`bcz_lib.catalog_search`'s, the pictures and the replay
:mod:`bcz_lib.episode_pictures`'; this module is the web application around them.

Bad input gets a 4xx page with a clear message: a malformed id
(``/episode/abc``, 400), an unknown one (``/episode/999999``, 404), a bad form
value (400), a stale undo (409). A POST from another site (an ``Origin`` that
is not this server) is refused (403), and while bound to loopback so is a
request for another host name (DNS rebinding).

Python API::

    with BrowserServer("data/demos") as server:   # a free port, in a thread
        print(server.url)

CLI (:mod:`bcz_lib.commands.browse`): ``bcz browse [--catalog PATH] [--port
8765] [--host 127.0.0.1]``, and ``bcz browse --screenshots DIR`` (or ``python
-m bcz_lib.commands browse --screenshots DIR``) drives headless Chromium
through a search, an episode and a re-annotation and writes ``search.png``,
``episode.png`` and ``reannotate.png`` (the README's images in
``docs/browser/``; needs Debian's ``chromium`` and ``chromium-driver``, see
``.ci/install_chromium.sh``, and ``selenium``), with the browser tests' driver
``tests/browser_driver.py``.

The pages are Jinja templates in ``bcz_lib/templates/`` (:data:`TEMPLATE_DIR`,
installed with the package).
"""

from __future__ import annotations

import hashlib
import html
import ipaddress
import os
import re
import socket
import threading
from collections import OrderedDict
from pathlib import Path
from typing import Any, Callable

from flask import Flask, Response, current_app, g, redirect, render_template, request
from werkzeug.exceptions import (BadRequest, Conflict, Forbidden, HTTPException, InternalServerError, NotFound,
                                 UnprocessableEntity)
from werkzeug.serving import WSGIRequestHandler, make_server

from bcz_lib.catalog import FLAGS, MAX_NOTE_CHARS, Catalog, EditConflictError
from bcz_lib.catalog_search import ROW_LIMIT, TIME_LIMIT_S, example_queries, run_search
from bcz_lib.episode_pictures import animation_gif, filmstrip_png, replay_html, signals_png
from bcz_lib.episodes import CorruptEpisodeError, Episode, read_episode, read_metadata

__all__ = ["BrowserServer", "create_app", "is_loopback"]

DEFAULT_PORT = 8765
#: The pages' Jinja templates (package data: base.html, search.html, episode.html, error.html).
TEMPLATE_DIR = Path(__file__).resolve().parent / "templates"
_ID = re.compile(r"[0-9]{1,18}")
#: one maker of each kind at a time (a replay costs a meshcat server process and a simulation)
_ASSET_LOCKS: dict[str, threading.Lock] = {n: threading.Lock() for n in ("_filmstrip", "_animation", "_signals",
                                                                           "_replay")}
_ASSET_CACHE: OrderedDict[tuple, bytes | str] = OrderedDict()  # (kind, file, mtime, size) -> made once
_ASSET_CACHE_SIZE = 32  # replays are about 1 MB, pictures tens of kB


def _cell(value: Any) -> str:
    if value is None:
        return "NULL"
    if isinstance(value, float):
        return f"{value:.3f}"
    if isinstance(value, bytes):
        return f"<{len(value)} bytes>"
    text = str(value)
    return text if len(text) <= 300 else text[:299] + "…"


# --------------------------------------------------------------------------- request helpers
def _catalog() -> Catalog:
    """This request's catalog (sqlite connections are per thread; the server runs one thread per request)."""
    if "catalog" not in g:
        g.catalog = Catalog(current_app.config["BCZ_CATALOG"], create=False)
    return g.catalog


def _close_catalog(_exc: BaseException | None) -> None:
    cat = g.pop("catalog", None)
    if cat is not None:
        cat.close()


def _page(template: str, status: int = 200, **context: Any) -> tuple[str, int]:
    cat = _catalog()
    return render_template(template, catalog_path=str(cat.path), n_episodes=len(cat), cell=_cell, **context), status


def _int_param(text: str | None, what: str) -> int | None:
    """A positive integer parameter (``None`` when absent); anything else is a 400 naming it."""
    if text is None:
        return None
    if not _ID.fullmatch(text.strip()):
        raise BadRequest(f"{what} must be a positive integer, got {text[:40]!r}")
    return int(text)


def _episode_row(raw: str) -> dict[str, Any]:
    """The catalog row of ``/episode/<raw>``: 400 for a malformed id, 404 for an unknown one."""
    if not _ID.fullmatch(raw):
        raise BadRequest(f"episode ids are positive integers (like /episode/12), not {raw[:40]!r}")
    try:
        return _catalog().get(int(raw))
    except KeyError:
        span = _catalog().query("SELECT MIN(id), MAX(id) FROM episodes")[0]
        known = f"its ids run from {span[0]} to {span[1]}" if span[0] is not None else "it is empty"
        raise NotFound(f"there is no episode {raw} in this catalog ({known})") from None


def _load(raw: str) -> tuple[Path, Episode]:
    """The episode file of ``/episode/<raw>``: 404 when missing, 422 when corrupt."""
    row = _episode_row(raw)
    path = _catalog().abspath(row["path"])
    try:
        return path, read_episode(path)
    except FileNotFoundError:
        raise NotFound(f"episode {raw}'s file {row['path']} is missing (`bcz db check` lists every problem)") from None
    except CorruptEpisodeError as e:
        raise UnprocessableEntity(str(e)) from None


def _asset(raw: str, make: Callable[[Path, Episode], bytes | str], mimetype: str) -> Response:
    """A picture or page made from the episode file alone: cached by file version, revalidated by ETag.

    Re-annotation never changes the file, so these are made once per file version.
    """
    row = _episode_row(raw)
    path = _catalog().abspath(row["path"])
    try:
        stat = path.stat()
    except FileNotFoundError:
        raise NotFound(f"episode {raw}'s file {row['path']} is missing (`bcz db check` lists every problem)") from None
    key = (make.__name__, str(path.resolve()), stat.st_mtime_ns, stat.st_size)
    etag = hashlib.sha1(repr(key).encode()).hexdigest()[:20]
    if etag in request.if_none_match:
        return Response(status=304, headers={"ETag": f'"{etag}"', "Cache-Control": "no-cache"})
    with _ASSET_LOCKS[make.__name__]:
        if key not in _ASSET_CACHE:
            _ASSET_CACHE[key] = make(*_load(raw))
            while len(_ASSET_CACHE) > _ASSET_CACHE_SIZE:
                _ASSET_CACHE.popitem(last=False)
        _ASSET_CACHE.move_to_end(key)
        data = _ASSET_CACHE[key]
    response = Response(data, mimetype=mimetype, headers={"Cache-Control": "no-cache"})
    response.set_etag(etag)
    return response


# --------------------------------------------------------------------------- views
def search_view() -> tuple[str, int]:
    """``GET /``: the SQL box, the examples, and the result of ``?sql=`` or ``?example=``."""
    cat = _catalog()
    examples = example_queries(cat)
    name, sql = request.args.get("example"), request.args.get("sql")
    if name is not None:
        if name not in examples:
            raise BadRequest(f"there is no example query {name[:40]!r}; the examples are: {', '.join(examples)}")
        sql = examples[name][1]
    result = run_search(cat, examples["recent"][1] if sql is None else sql)
    schema = {t: [r[1] for r in cat.query(f"PRAGMA table_info({t})")] for t in ("episodes", "edits")}
    return _page("search.html", result.status, result=result, examples=examples, schema=schema,
                 row_limit=ROW_LIMIT, time_limit=TIME_LIMIT_S)


def _edit_message(cat: Catalog, edit_id: int, verb: str) -> str:
    rows = cat.query("SELECT episode_id, field, old_value, new_value FROM edits WHERE edit_id = ?", (edit_id,))
    if not rows:
        raise BadRequest(f"there is no edit {edit_id} in this catalog")
    episode_id, field_name, old, new = rows[0]
    old, new = (_cell(v).replace("\n", " | ") or "(empty)" for v in (old, new))
    if verb == "undone":
        return f"Undid edit {edit_id}: episode {episode_id}'s {field_name} is back to {old} (was {new})."
    return (f"Saved edit {edit_id}: episode {episode_id}'s {field_name} {old} → {new}. "
            "It is in the catalog now (`bcz db query`), logged with its old value; Undo reverts it.")


def episode_view(raw: str) -> tuple[str, int]:
    """``GET /episode/<id>``: metadata, pictures, replay and the re-annotation forms."""
    cat = _catalog()
    row = _episode_row(raw)
    message = None
    for param, verb in (("edit", "saved"), ("undone", "undone")):
        edit_id = _int_param(request.args.get(param), param)
        if edit_id is not None:
            message = _edit_message(cat, edit_id, verb)
    file_meta: dict[str, Any] = {}
    file_problem = None
    try:
        meta = read_metadata(cat.abspath(row["path"]))
        file_meta = {k: v for k, v in sorted(meta.items()) if k not in row}
        file_meta["success (label at recording)"] = meta.get("success")
    except FileNotFoundError:
        file_problem = f"The episode file {row['path']} is missing (`bcz db check` lists every problem)."
    except CorruptEpisodeError as e:
        file_problem = str(e)
    history = cat.query("SELECT edit_id, edited_at, field, old_value, new_value, undone FROM edits "
                        "WHERE episode_id = ? ORDER BY edit_id DESC LIMIT 50", (row["id"],)).dicts()
    return _page("episode.html", row=row, message=message, detector=file_meta.get("detector_success"),
                 file_meta=file_meta, file_problem=file_problem, history=history, last_edit=cat.last_edit(),
                 flags=FLAGS, current_flags=cat.flags(row["id"]), max_note=MAX_NOTE_CHARS)


def _filmstrip(_path: Path, episode: Episode) -> bytes:
    return filmstrip_png(episode)


def _animation(_path: Path, episode: Episode) -> bytes:
    return animation_gif(episode)


def _signals(_path: Path, episode: Episode) -> bytes:
    return signals_png(episode)


def _replay(_path: Path, episode: Episode) -> str:
    return replay_html(episode)


def filmstrip_view(raw: str) -> Response:
    return _asset(raw, _filmstrip, "image/png")


def animation_view(raw: str) -> Response:
    return _asset(raw, _animation, "image/gif")


def signals_view(raw: str) -> Response:
    return _asset(raw, _signals, "image/png")


def replay_view(raw: str) -> Response:
    return _asset(raw, _replay, "text/html")


def _after_edit(episode_id: int, edit_id: int | None) -> Response:
    target = f"/episode/{episode_id}" + (f"?edit={edit_id}" if edit_id is not None else "")
    return redirect(target, code=303)


def _form(name: str) -> str:
    value = request.form.get(name)
    if value is None:
        raise BadRequest(f"the form lacks the field {name!r}")
    return value


def success_view(raw: str) -> Response:
    """``POST /episode/<id>/success`` (``success=0|1``): relabel, logged."""
    row = _episode_row(raw)
    value = _form("success").strip()
    if value not in ("0", "1"):
        raise BadRequest(f"success must be 0 or 1, got {value[:20]!r}")
    return _after_edit(row["id"], _catalog().relabel(row["id"], int(value)))


def note_view(raw: str) -> Response:
    """``POST /episode/<id>/note`` (``note=TEXT``): append a note line, logged."""
    row = _episode_row(raw)
    try:
        edit_id = _catalog().add_note(row["id"], _form("note"))
    except ValueError as e:
        raise BadRequest(str(e)) from None
    return _after_edit(row["id"], edit_id)


def flag_view(raw: str) -> Response:
    """``POST /episode/<id>/flag`` (``flag=NAME``, ``action=set|clear``): set or clear a flag, logged."""
    row = _episode_row(raw)
    action = request.form.get("action", "set")
    if action not in ("set", "clear"):
        raise BadRequest(f"action must be 'set' or 'clear', got {action[:20]!r}")
    try:
        edit_id = _catalog().set_flag(row["id"], _form("flag"), on=action == "set")
    except ValueError as e:
        raise BadRequest(str(e)) from None
    return _after_edit(row["id"], edit_id)


def undo_view() -> Response:
    """``POST /undo`` (``edit_id=N``): undo the catalog's most recent edit, if it still is N."""
    edit_id = _int_param(_form("edit_id"), "edit_id")
    try:
        done = _catalog().undo_last_edit(expect=edit_id)
    except EditConflictError as e:
        raise Conflict(str(e)) from None
    return redirect(f"/episode/{done['episode_id']}?undone={done['edit_id']}", code=303)


def error_view(error: HTTPException) -> tuple[str, int]:
    """Every 4xx/5xx as a page with the message (never a traceback)."""
    message = error.description or error.name
    try:
        return _page("error.html", error.code or 500, code=error.code, name=error.name, message=message)
    except Exception:  # noqa: BLE001 - e.g. the catalog vanished: still answer plainly
        return f"{error.code} {error.name}: {html.escape(str(message))}", error.code or 500


def crash_view(error: Exception) -> tuple[str, int]:
    """An unexpected error: logged with its traceback on the server, a one-line message in the page."""
    current_app.logger.exception("error while serving %s", request.path)
    return error_view(InternalServerError(f"the browser hit an internal error ({type(error).__name__}: {error}); "
                                          "the server's log has the details"))


def is_loopback(host: str) -> bool:
    """True for a loopback address (``127.0.0.1``, ``::1``, ``[::1]``) or ``localhost``: this machine only."""
    name = host.strip("[]")
    if name == "localhost":
        return True
    try:
        return ipaddress.ip_address(name).is_loopback
    except ValueError:
        return False


def _host_name(host_header: str) -> str:
    """``127.0.0.1:8765`` -> ``127.0.0.1``; ``[::1]:8765`` -> ``::1``."""
    if host_header.startswith("["):
        return host_header[1:].split("]", 1)[0]
    return host_header.rsplit(":", 1)[0] if host_header.count(":") == 1 else host_header


def guard_request() -> None:
    """Refuse cross-site form posts and (on loopback) other host names (DNS rebinding)."""
    if current_app.config["BCZ_LOOPBACK_ONLY"] and not is_loopback(_host_name(request.host)):
        raise Forbidden(f"this browser serves loopback only; refused the host name {request.host[:60]!r}")
    origin = request.headers.get("Origin")
    if request.method == "POST" and origin not in (None, "null") and origin.rstrip("/") != request.host_url.rstrip("/"):
        raise Forbidden(f"refused a form posted from another site ({origin[:60]!r})")


def create_app(catalog: str | os.PathLike, *, loopback_only: bool = True) -> Flask:
    """The Flask application browsing ``catalog`` (a ``.sqlite`` file or its dataset directory).

    ``FileNotFoundError`` when there is no catalog there. Debug mode is off.
    """
    with Catalog(catalog, create=False) as cat:
        path = cat.path.resolve()
    app = Flask(__name__, template_folder=str(TEMPLATE_DIR))
    app.config.update(BCZ_CATALOG=str(path), BCZ_LOOPBACK_ONLY=bool(loopback_only), DEBUG=False,
                      MAX_CONTENT_LENGTH=64 * 1024, PROPAGATE_EXCEPTIONS=False)
    app.before_request(guard_request)
    app.teardown_appcontext(_close_catalog)
    app.register_error_handler(HTTPException, error_view)
    app.register_error_handler(Exception, crash_view)
    routes: list[tuple[str, Callable[..., Any], tuple[str, ...]]] = [
        ("/", search_view, ("GET",)),
        ("/episode/<raw>", episode_view, ("GET",)),
        ("/episode/<raw>/filmstrip.png", filmstrip_view, ("GET",)),
        ("/episode/<raw>/play.gif", animation_view, ("GET",)),
        ("/episode/<raw>/signals.png", signals_view, ("GET",)),
        ("/episode/<raw>/replay.html", replay_view, ("GET",)),
        ("/episode/<raw>/success", success_view, ("POST",)),
        ("/episode/<raw>/note", note_view, ("POST",)),
        ("/episode/<raw>/flag", flag_view, ("POST",)),
        ("/undo", undo_view, ("POST",)),
    ]
    for rule, view, methods in routes:
        app.add_url_rule(rule, view.__name__, view, methods=list(methods))
    return app


# --------------------------------------------------------------------------- serving
def _listen(host: str, port: int) -> socket.socket:
    """A listening TCP socket on ``host:port`` (0: a free port)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((host.strip("[]"), port))
        sock.listen(128)
    except OSError:
        sock.close()
        raise
    return sock


class _QuietHandler(WSGIRequestHandler):
    """No line per request (a notebook cell, the tests); errors are still logged."""

    def log_request(self, code: int | str = "-", size: int | str = "-") -> None:
        pass


class BrowserServer:
    """The browser on ``host:port`` (0: a free port) in a background thread; ``close()`` stops it.

    >>> with BrowserServer("data/demos") as server:   # doctest: +SKIP
    ...     urllib.request.urlopen(server.url).read()
    """

    def __init__(self, catalog: str | os.PathLike, host: str = "127.0.0.1", port: int = 0, *,
                 log_requests: bool = False) -> None:
        self.app = create_app(catalog, loopback_only=is_loopback(host))
        sock = _listen(host, int(port))  # an OSError here (port in use), not werkzeug's sys.exit
        handler = WSGIRequestHandler if log_requests else _QuietHandler
        try:
            self._server = make_server(host, sock.getsockname()[1], self.app, threaded=True, fd=sock.fileno(),
                                       request_handler=handler)
        finally:
            sock.close()  # werkzeug serves a duplicate of the descriptor
        self.host, self.port = host, int(self._server.server_address[1])
        shown = f"[{host}]" if ":" in host else host
        self.url = f"http://{shown}:{self.port}/"
        self._thread: threading.Thread | None = None

    def start(self) -> "BrowserServer":
        """Serve in a daemon thread (returns at once)."""
        self._thread = threading.Thread(target=self._server.serve_forever, name="bcz-browse", daemon=True)
        self._thread.start()
        return self

    def serve_forever(self) -> None:
        """Serve in this thread until interrupted (the CLI)."""
        self._server.serve_forever()

    def close(self) -> None:
        """Stop serving and release the port (safe to call twice)."""
        if self._thread is not None:
            self._server.shutdown()
            self._thread.join(timeout=10)
            self._thread = None
        self._server.server_close()

    def __enter__(self) -> "BrowserServer":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()
