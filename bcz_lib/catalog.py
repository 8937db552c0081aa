"""The SQL-searchable episode catalog and ``bcz db`` (chapter 2; paper §4, App. G).

BC-Z's operators browsed their demonstrations with SQL queries over episode
metadata and re-annotated the ones they had mislabelled (App. G, "Data
Annotation Visualization"). Here the catalog is one SQLite file next to the
episode files (:mod:`bcz_lib.episodes`) it indexes; paths are stored relative
to the catalog's directory, so a dataset directory can be moved as a whole.

Schema (format 1)::

    episodes(
      id            INTEGER PRIMARY KEY,   -- stable episode id
      task          TEXT    NOT NULL,      -- the task sentence (bcz_lib.tasks)
      family        TEXT    NOT NULL,      -- '21-task' | '79-task' | 'heldout'
      skill         TEXT    NOT NULL,      -- 'pick-place', 'push', ...
      kind          TEXT    NOT NULL,      -- 'expert' | 'hgdagger' | 'human'
      operator      TEXT,                  -- who drove (bcz_lib.operators, or a person's name)
      robot         INTEGER,               -- robot variant 0..11 (bcz_lib.sim.variation)
      seed          INTEGER,               -- the env seed: same seed, same initial scene
      distractors   TEXT,                  -- '1' or '4-5'
      image_size    INTEGER,
      success       INTEGER NOT NULL,      -- 0 / 1, the label (re-annotatable: relabel)
      length        INTEGER NOT NULL,      -- control steps T
      interventions INTEGER NOT NULL,      -- take-overs of the policy (§4's intervention rate)
      split         TEXT    NOT NULL,      -- 'train' | 'val' | 'heldout-eval' | 'test' | ...
      created_at    TEXT    NOT NULL,      -- ISO 8601, UTC
      path          TEXT    NOT NULL UNIQUE, -- episode file, relative to the catalog's directory
      notes         TEXT    NOT NULL DEFAULT '',  -- free-form flags ("arm occludes the cup", ...)
      CHECK (NOT (family = 'heldout' AND split = 'train')))
    -- indices on task, kind, success, split
    edits(edit_id INTEGER PRIMARY KEY, episode_id, field, old_value, new_value,
          edited_at TEXT, undone INTEGER)   -- every re-annotation, so it can be undone
    meta(key TEXT PRIMARY KEY, value TEXT)  -- schema_version

The catalog's directory holds its episodes: every ``*.npz`` below it is taken
to be one (``check`` reports those not catalogued).

Rules the catalog enforces: an episode of a held-out task can never be in the
``train`` split (zero-shot means no demonstration of it is trained on; checked
in :meth:`Catalog.add` and by the table's CHECK constraint); an episode is
added only from a complete, readable file (so a crash can never catalogue a
half-written episode); every write is one transaction; a file that is not a
catalog is named, never written. Queries run over a separate read-only
connection (``mode=ro``), so ``bcz db query`` cannot change anything.

Python API (the notebook's)::

    cat = Catalog("data/demos/catalog.sqlite"); cat.add("episodes/000001.npz", split="train")
    cat.query("SELECT task, AVG(success) FROM episodes GROUP BY task")
    cat.relabel(17, success=False); cat.undo_last_edit(); print(cat.check())
    cat.add_note(17, "arm occludes the cup"); cat.set_flag(17, "occluded target")

Notes and flags live in the ``notes`` column, one entry a line; a flag is a line
``flag: <name>`` with a name from :data:`FLAGS` (so ``WHERE notes LIKE '%flag:
hardware fault%'`` finds them). Like every edit they are logged in ``edits`` with
their old value and undoable. The episode browser (:mod:`bcz_lib.browse`,
``bcz browse``) makes all of this a web page.

CLI (:mod:`bcz_lib.commands.db`): ``bcz db --catalog PATH query "SELECT ..."``, ``bcz db relabel ID
--success 0|1``, ``bcz db undo``, ``bcz db check`` (exit status 1 when there are problems).
"""

from __future__ import annotations

import os
import sqlite3
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

from bcz_lib.episodes import SUFFIX, CorruptEpisodeError, Episode, is_temp_file, read_episode
from bcz_lib.runs import now
from bcz_lib.tasks import get_task

SCHEMA_VERSION = 1
DEFAULT_NAME = "catalog.sqlite"
SPLITS: tuple[str, ...] = ("train", "val", "heldout-eval", "test")
#: Fields :meth:`Catalog.edit` may change (the rest describe what was recorded).
EDITABLE: tuple[str, ...] = ("success", "split", "notes")
#: Flags an annotator can put on an episode (App. G re-annotation); stored as ``flag: <name>`` lines in ``notes``.
FLAGS: tuple[str, ...] = ("hardware fault", "occluded target", "wrong task", "wrong label", "operator error",
                          "simulation glitch")
FLAG_PREFIX = "flag: "
MAX_NOTE_CHARS = 500
#: The only PRAGMAs a read-only query may run: schema introspection, no settings.
READ_PRAGMAS: frozenset[str] = frozenset({
    "table_info", "table_xinfo", "table_list", "index_list", "index_info", "index_xinfo", "foreign_key_list",
    "database_list", "collation_list", "function_list", "pragma_list", "compile_options"})
_READ_ACTIONS = frozenset({sqlite3.SQLITE_SELECT, sqlite3.SQLITE_READ, sqlite3.SQLITE_FUNCTION,
                           sqlite3.SQLITE_RECURSIVE})
_ACTION_NAMES = {getattr(sqlite3, f"SQLITE_{n}"): n.replace("_", " ") for n in (
    "ATTACH", "DETACH", "PRAGMA", "TRANSACTION", "SAVEPOINT", "INSERT", "UPDATE", "DELETE", "ALTER_TABLE",
    "ANALYZE", "REINDEX", "CREATE_TABLE", "CREATE_TEMP_TABLE", "CREATE_INDEX", "CREATE_TEMP_INDEX",
    "CREATE_VIEW", "CREATE_TEMP_VIEW", "CREATE_TRIGGER", "CREATE_TEMP_TRIGGER", "CREATE_VTABLE", "DROP_TABLE",
    "DROP_TEMP_TABLE", "DROP_INDEX", "DROP_TEMP_INDEX", "DROP_VIEW", "DROP_TEMP_VIEW", "DROP_TRIGGER",
    "DROP_TEMP_TRIGGER", "DROP_VTABLE")}

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta(key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS episodes(
  id            INTEGER PRIMARY KEY,
  task          TEXT    NOT NULL,
  family        TEXT    NOT NULL,
  skill         TEXT    NOT NULL,
  kind          TEXT    NOT NULL CHECK (kind IN ('expert', 'hgdagger', 'human')),
  operator      TEXT,
  robot         INTEGER,
  seed          INTEGER,
  distractors   TEXT,
  image_size    INTEGER,
  success       INTEGER NOT NULL CHECK (success IN (0, 1)),
  length        INTEGER NOT NULL CHECK (length >= 0),
  interventions INTEGER NOT NULL DEFAULT 0,
  split         TEXT    NOT NULL,
  created_at    TEXT    NOT NULL,
  path          TEXT    NOT NULL UNIQUE,
  notes         TEXT    NOT NULL DEFAULT '',
  CHECK (NOT (family = 'heldout' AND split = 'train'))
);
CREATE INDEX IF NOT EXISTS episodes_task ON episodes(task);
CREATE INDEX IF NOT EXISTS episodes_kind ON episodes(kind);
CREATE INDEX IF NOT EXISTS episodes_success ON episodes(success);
CREATE INDEX IF NOT EXISTS episodes_split ON episodes(split);
CREATE TABLE IF NOT EXISTS edits(
  edit_id    INTEGER PRIMARY KEY,
  episode_id INTEGER NOT NULL REFERENCES episodes(id),
  field      TEXT    NOT NULL,
  old_value,
  new_value,
  edited_at  TEXT    NOT NULL,
  undone     INTEGER NOT NULL DEFAULT 0
);
"""


class NotACatalogError(ValueError):
    """A catalog path names a file that is not a catalog (a wrong path, a damaged file, another database)."""


class HeldoutSplitError(ValueError):
    """An episode of a held-out task offered for the ``train`` split (never allowed)."""


class ReadOnlyQueryError(RuntimeError):
    """A statement given to :meth:`Catalog.query` that would change the catalog."""


class QueryTimeoutError(RuntimeError):
    """A query stopped because it ran past its ``timeout_s`` (:meth:`Catalog.query`)."""


class EditConflictError(RuntimeError):
    """``undo_last_edit(expect=N)`` when the most recent edit is no longer N (someone edited meanwhile)."""


class Rows(list):
    """Query result: a list of row tuples with ``columns``; prints as a table (and as HTML in Jupyter)."""

    def __init__(self, columns: Sequence[str], rows: Iterable[tuple], truncated: bool = False) -> None:
        super().__init__(rows)
        self.columns = list(columns)
        self.truncated = truncated  # more rows matched than ``max_rows`` (Catalog.query)

    def dicts(self) -> list[dict[str, Any]]:
        """The rows as ``{column: value}`` dicts."""
        return [dict(zip(self.columns, r)) for r in self]

    def table(self, max_width: int = 60) -> str:
        """A plain-text table (what ``bcz db query`` prints)."""
        def cell(v: Any) -> str:
            s = f"{v:.3f}" if isinstance(v, float) else ("NULL" if v is None else str(v))
            return s if len(s) <= max_width else s[: max_width - 1] + "…"

        body = [[cell(v) for v in r] for r in self]
        widths = [max([len(c)] + [len(r[i]) for r in body]) for i, c in enumerate(self.columns)]
        line = lambda cells: "  ".join(c.ljust(w) for c, w in zip(cells, widths)).rstrip()  # noqa: E731
        out = [line(self.columns), "  ".join("-" * w for w in widths)] + [line(r) for r in body]
        out.append(f"({len(self)} row{'s' if len(self) != 1 else ''})")
        return "\n".join(out)

    def __str__(self) -> str:
        return self.table()

    def _repr_html_(self) -> str:
        import html

        head = "".join(f"<th>{html.escape(c)}</th>" for c in self.columns)
        body = "".join("<tr>" + "".join(f"<td>{html.escape(str(v))}</td>" for v in r) + "</tr>" for r in self)
        return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table><p>{len(self)} rows</p>"


@dataclass
class CheckReport:
    """What :meth:`Catalog.check` found; ``ok`` when catalog and files agree."""

    episodes: int = 0
    files: int = 0
    missing: list[tuple[int, str]] = field(default_factory=list)  # (id, path): catalogued, no file
    corrupt: list[tuple[int | None, str, str]] = field(default_factory=list)  # (id or None, path, reason)
    uncatalogued: list[str] = field(default_factory=list)  # episode files on disk the catalog lacks
    length_mismatch: list[tuple[int, str, int, int]] = field(default_factory=list)  # (id, path, catalog, file)
    task_mismatch: list[tuple[int, str, str, str]] = field(default_factory=list)  # (id, path, catalog, file)
    temp_files: list[str] = field(default_factory=list)  # stray .tmp files of an interrupted write
    heldout_in_train: list[int] = field(default_factory=list)

    @property
    def problems(self) -> list[str]:
        """One readable line per problem (empty when ``ok``)."""
        out = [f"missing file: episode {i} -> {p}" for i, p in self.missing]
        out += [f"corrupt file: {p}" + (f" (episode {i})" if i is not None else " (not catalogued)") + f": {r}"
                for i, p, r in self.corrupt]
        out += [f"not catalogued: {p}" for p in self.uncatalogued]
        out += [f"length mismatch: episode {i} ({p}) catalog says {a} steps, file holds {b}"
                for i, p, a, b in self.length_mismatch]
        out += [f"task mismatch: episode {i} ({p}) catalog says {a!r}, file says {b!r}"
                for i, p, a, b in self.task_mismatch]
        out += [f"stray temp file of an interrupted write (safe to delete): {p}" for p in self.temp_files]
        out += [f"held-out task in the train split: episode {i}" for i in self.heldout_in_train]
        return out

    @property
    def ok(self) -> bool:
        return not self.problems

    def __str__(self) -> str:
        head = f"{self.episodes} episodes catalogued, {self.files} episode files on disk: "
        if self.ok:
            return head + "catalog and files agree."
        return head + f"{len(self.problems)} problem(s)\n" + "\n".join("  " + p for p in self.problems)


class Catalog:
    """An SQLite catalog of episode files (see the module docstring for the schema and rules).

    ``path`` is the ``.sqlite`` file (created with its schema if missing) or a
    directory, meaning ``<dir>/catalog.sqlite``.
    """

    def __init__(self, path: str | os.PathLike, *, create: bool = True) -> None:
        p = Path(path)
        if p.is_dir() or (not p.suffix and not p.exists()):
            p = p / DEFAULT_NAME
        if not p.exists() and not create:
            raise FileNotFoundError(f"no catalog at {str(p)!r} (run `bcz collect --out DIR` first, or pass --catalog)")
        p.parent.mkdir(parents=True, exist_ok=True)
        self.path = p
        self.root = p.parent.resolve()
        self._db = sqlite3.connect(p, isolation_level=None, timeout=30.0)
        try:  # raises before anything is written: a file that is not a catalog is left as it was
            tables = {r[0] for r in self._db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
            if tables and "meta" not in tables:  # another program's database: no tables of ours go into it
                raise sqlite3.DatabaseError(f"a database without the catalog's tables (it has {sorted(tables)})")
            self._db.execute("PRAGMA synchronous=FULL")
            self._db.execute("PRAGMA foreign_keys=ON")
            self._db.executescript("BEGIN IMMEDIATE;" + _SCHEMA + "INSERT OR IGNORE INTO meta VALUES "
                                   f"('schema_version', '{SCHEMA_VERSION}'); COMMIT;")
        except sqlite3.DatabaseError as error:
            self._db.close()
            if getattr(error, "sqlite_errorcode", sqlite3.SQLITE_NOTADB) not in (sqlite3.SQLITE_NOTADB,
                                                                                 sqlite3.SQLITE_CORRUPT):
                raise  # busy (another writer), read-only, a disk error: the file may well be a catalog
            raise NotACatalogError(f"{str(p)!r} is not a catalog (SQLite: {error}): pass the catalog.sqlite that "
                                   "`bcz collect` (or `bcz human-videos`) wrote, or its directory") from error
        self._ro: sqlite3.Connection | None = None
        self._denied: list[str] = []  # what the read-only connection's authorizer refused in the last query

    # ------------------------------------------------------------ plumbing
    def _transaction(self) -> "_Tx":
        return _Tx(self._db)

    def close(self) -> None:
        """Close both connections."""
        for c in (self._db, self._ro):
            if c is not None:
                c.close()
        self._ro = None

    def __enter__(self) -> "Catalog":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __len__(self) -> int:
        return int(self._db.execute("SELECT COUNT(*) FROM episodes").fetchone()[0])

    def relpath(self, path: str | os.PathLike) -> str:
        """``path`` relative to the catalog directory (POSIX); it must lie inside it."""
        p = Path(path)
        p = (p if p.is_absolute() else self.root / p).resolve()
        try:
            return p.relative_to(self.root).as_posix()
        except ValueError:
            raise ValueError(f"episode file {str(p)!r} is outside the catalog directory {str(self.root)!r}") from None

    def abspath(self, relpath: str) -> Path:
        """The absolute path of a catalogued (relative) path."""
        return self.root / relpath

    # ------------------------------------------------------------ writing
    def _row(self, path: str | os.PathLike, split: str, notes: str) -> tuple:
        rel = self.relpath(path)
        episode = read_episode(self.abspath(rel))  # complete and readable, or CorruptEpisodeError
        meta = episode.metadata
        task = get_task(meta["task"])
        if not split:
            raise ValueError("split must be a non-empty string, e.g. 'train', 'val' or 'heldout-eval'")
        if task.family == "heldout" and split == "train":
            raise HeldoutSplitError(
                f"{task.sentence!r} is a held-out task: its episodes may be catalogued for evaluation "
                f"(split 'heldout-eval'), never for training (split 'train'); file {rel}")
        return (task.sentence, task.family, task.skill, meta["kind"], meta.get("operator"), meta.get("robot"),
                meta.get("seed"), None if meta.get("distractors") is None else str(meta.get("distractors")),
                meta.get("image_size"), int(bool(meta["success"])), episode.length,
                int(meta.get("interventions", 0)), split, meta.get("created_at") or now(), rel, notes)

    _INSERT = ("INSERT INTO episodes(task, family, skill, kind, operator, robot, seed, distractors, image_size, "
               "success, length, interventions, split, created_at, path, notes) "
               "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)")

    def add(self, path: str | os.PathLike, *, split: str = "train", notes: str = "") -> int:
        """Catalogue one episode file (already durably written); return its id.

        The file is read in full first (a corrupt one raises
        :class:`~bcz_lib.episodes.CorruptEpisodeError`); a held-out task with
        ``split="train"`` raises :class:`HeldoutSplitError`; a path already
        catalogued raises ``sqlite3.IntegrityError``. One transaction.
        """
        row = self._row(path, split, notes)
        with self._transaction():
            return int(self._db.execute(self._INSERT, row).lastrowid)

    def add_many(self, items: Iterable[tuple[str | os.PathLike, str]]) -> list[int]:
        """Catalogue several ``(path, split)`` files in one transaction (all or none)."""
        rows = [self._row(p, s, "") for p, s in items]
        with self._transaction():
            return [int(self._db.execute(self._INSERT, r).lastrowid) for r in rows]

    def edit(self, episode_id: int, field_name: str, value: Any) -> int:
        """Change one editable field (``success``, ``split``, ``notes``) of an episode, logged in ``edits``;
        returns the edit's id (:meth:`undo_last_edit` reverts it)."""
        if value is None:
            raise ValueError(f"{field_name} cannot be set to None")
        if field_name == "success" and value not in (0, 1, True, False):
            raise ValueError(f"success must be 0 or 1, got {value!r}")
        edit_id = self._edit(episode_id, field_name, lambda old: value)
        assert edit_id is not None
        return edit_id

    def _edit(self, episode_id: int, field_name: str, change: Callable[[Any], Any]) -> int | None:
        """One logged edit in one transaction: ``change(old value)`` is the new value (``None``: no edit)."""
        if field_name not in EDITABLE:
            raise ValueError(f"only {', '.join(EDITABLE)} can be edited, not {field_name!r}")
        with self._transaction():  # read, check and write under the same lock: concurrent edits never interleave
            row = self._db.execute("SELECT family, success, split, notes FROM episodes WHERE id = ?",
                                   (int(episode_id),)).fetchone()
            if row is None:
                raise KeyError(f"no episode with id {episode_id} in {str(self.path)!r}")
            family, old = row[0], dict(zip(("success", "split", "notes"), row[1:]))[field_name]
            value = change(old)
            if value is None:
                return None
            if field_name == "success":
                value = int(bool(value))
            if field_name == "split" and family == "heldout" and value == "train":
                raise HeldoutSplitError(f"episode {episode_id} is of a held-out task: it can never be in 'train'")
            self._db.execute(f"UPDATE episodes SET {field_name} = ? WHERE id = ?", (value, int(episode_id)))
            cur = self._db.execute("INSERT INTO edits(episode_id, field, old_value, new_value, edited_at) "
                                   "VALUES (?, ?, ?, ?, ?)", (int(episode_id), field_name, old, value, now()))
            return int(cur.lastrowid)

    def relabel(self, episode_id: int, success: bool | int) -> int:
        """Re-annotate an episode's success label (App. G); logged, so :meth:`undo_last_edit` can revert it."""
        return self.edit(episode_id, "success", success)

    def undo_last_edit(self, expect: int | None = None) -> dict[str, Any] | None:
        """Revert the most recent edit not yet undone; return what was undone (``None`` if nothing).

        ``expect``: the edit id the caller showed its user; if the most recent edit is
        another one, nothing is undone and :class:`EditConflictError` is raised.
        """
        with self._transaction():
            row = self._db.execute("SELECT edit_id, episode_id, field, old_value, new_value FROM edits "
                                   "WHERE undone = 0 ORDER BY edit_id DESC LIMIT 1").fetchone()
            if row is None:
                if expect is not None:
                    raise EditConflictError(f"edit {expect} is not the most recent edit: there is nothing to undo")
                return None
            edit_id, episode_id, field_name, old, new = row
            if expect is not None and int(expect) != edit_id:
                raise EditConflictError(f"edit {expect} is not the most recent edit (edit {edit_id} is): "
                                        "reload the page and undo again")
            self._db.execute(f"UPDATE episodes SET {field_name} = ? WHERE id = ?", (old, episode_id))
            self._db.execute("UPDATE edits SET undone = 1 WHERE edit_id = ?", (edit_id,))
        return {"edit_id": edit_id, "episode_id": episode_id, "field": field_name, "restored": old, "was": new}

    def last_edit(self) -> dict[str, Any] | None:
        """The most recent edit not yet undone (what :meth:`undo_last_edit` would revert), or ``None``."""
        rows = self.query("SELECT * FROM edits WHERE undone = 0 ORDER BY edit_id DESC LIMIT 1").dicts()
        return rows[0] if rows else None

    def add_note(self, episode_id: int, text: str) -> int:
        """Append one line of free text to an episode's ``notes``; logged (old value kept) and undoable."""
        line = _clean_note(text)
        edit_id = self._edit(episode_id, "notes", lambda notes: _append_line(notes, line))
        assert edit_id is not None
        return edit_id

    def flags(self, episode_id: int) -> list[str]:
        """The flags (:data:`FLAGS`) set on an episode, in the order they were added."""
        return [ln[len(FLAG_PREFIX):] for ln in self.get(episode_id)["notes"].splitlines()
                if ln.startswith(FLAG_PREFIX)]

    def set_flag(self, episode_id: int, flag: str, on: bool = True) -> int | None:
        """Set (or with ``on=False`` clear) a flag from :data:`FLAGS`, logged and undoable; returns the edit id,
        or ``None`` when the flag was already as asked (nothing changes)."""
        if flag not in FLAGS:
            raise ValueError(f"unknown flag {flag!r}; flags are: {', '.join(FLAGS)}")
        line = FLAG_PREFIX + flag

        def change(notes: str) -> str | None:
            lines = notes.splitlines()
            if (line in lines) == bool(on):
                return None
            return _append_line(notes, line) if on else "\n".join(ln for ln in lines if ln != line)

        return self._edit(episode_id, "notes", change)

    # ------------------------------------------------------------ reading
    def _readonly(self) -> sqlite3.Connection:
        if self._ro is None:
            uri = self.path.resolve().as_uri() + "?mode=ro"
            self._ro = sqlite3.connect(uri, uri=True, timeout=30.0)
            self._ro.execute("PRAGMA query_only=ON")
            self._ro.set_authorizer(self._authorize)  # no ATTACH (it creates files), no settings PRAGMAs
            if hasattr(self._ro, "setlimit"):  # Python >= 3.11: no gigabyte strings or blobs
                self._ro.setlimit(sqlite3.SQLITE_LIMIT_LENGTH, 50_000_000)
        return self._ro

    def _authorize(self, action: int, arg1: str | None, arg2: str | None, *_: object) -> int:
        """sqlite3 authorizer of the read-only connection: reads, functions and schema PRAGMAs only."""
        if action in _READ_ACTIONS or (action == sqlite3.SQLITE_PRAGMA and (arg1 or "").lower() in READ_PRAGMAS):
            return sqlite3.SQLITE_OK
        name = _ACTION_NAMES.get(action, f"action {action}")
        self._denied.append(f"{name} {arg1}" if arg1 else name)
        return sqlite3.SQLITE_DENY

    def query(self, sql: str, params: Sequence[Any] | dict[str, Any] = (), *, max_rows: int | None = None,
              timeout_s: float | None = None) -> Rows:
        """Run one SQL statement over a read-only connection; return :class:`Rows`.

        A statement that would write (``UPDATE``, ``DELETE``, ...), ``ATTACH`` a
        database, change a setting (``PRAGMA``) or hold more than one statement
        raises :class:`ReadOnlyQueryError`: use :meth:`relabel` / :meth:`edit`
        instead. ``max_rows``: keep at most that many rows (``Rows.truncated``
        says more matched). ``timeout_s``: stop a query that runs longer
        (:class:`QueryTimeoutError`).
        """
        db = self._readonly()
        self._denied.clear()
        if timeout_s is not None:
            deadline = time.monotonic() + float(timeout_s)
            db.set_progress_handler(lambda: int(time.monotonic() > deadline), 1000)
        try:
            cur = db.execute(sql, params)
            rows = cur.fetchall() if max_rows is None else cur.fetchmany(int(max_rows) + 1)
        except sqlite3.ProgrammingError as e:  # (a DatabaseError too: caught first)
            if "one statement" in str(e):
                raise ReadOnlyQueryError("query runs exactly one SQL statement (no ';'-separated scripts)") from None
            raise
        except sqlite3.DatabaseError as e:
            msg = str(e)
            if timeout_s is not None and "interrupted" in msg:
                raise QueryTimeoutError(f"the query ran longer than {timeout_s:g} s and was stopped") from None
            if self._denied:
                raise ReadOnlyQueryError(
                    f"refused {', '.join(dict.fromkeys(self._denied))}: the catalog query connection is read-only; "
                    "to re-annotate use `bcz db relabel ID --success 0|1` or Catalog.relabel / Catalog.edit") from None
            if not isinstance(e, sqlite3.OperationalError):
                raise
            if "readonly" in msg or "read-only" in msg or "query_only" in msg or "attempt to write" in msg:
                raise ReadOnlyQueryError(
                    f"the catalog query connection is read-only ({msg}); to re-annotate use "
                    f"`bcz db relabel ID --success 0|1` or Catalog.relabel / Catalog.edit") from None
            raise
        finally:
            if timeout_s is not None:
                db.set_progress_handler(None, 0)
        truncated = max_rows is not None and len(rows) > int(max_rows)
        columns = [d[0] for d in cur.description] if cur.description else []
        return Rows(columns, rows[: int(max_rows)] if truncated else rows, truncated=truncated)

    def paths(self) -> dict[str, int]:
        """``{relative path: id}`` of every catalogued episode."""
        return {p: i for i, p in self._db.execute("SELECT id, path FROM episodes")}

    def get(self, episode_id: int) -> dict[str, Any]:
        """One episode's catalog row as a dict."""
        rows = self.query("SELECT * FROM episodes WHERE id = ?", (int(episode_id),)).dicts()
        if not rows:
            raise KeyError(f"no episode with id {episode_id}")
        return rows[0]

    def load(self, episode_id: int) -> Episode:
        """The :class:`~bcz_lib.episodes.Episode` of a catalogued id (its label is the catalog's)."""
        row = self.get(episode_id)
        episode = read_episode(self.abspath(row["path"]))
        episode.metadata = {**episode.metadata, "success": bool(row["success"]), "id": row["id"],
                            "split": row["split"], "notes": row["notes"]}
        return episode

    def check(self) -> CheckReport:
        """Verify catalog and files agree: missing, corrupt, uncatalogued, mismatched files, stray temp files."""
        report = CheckReport()
        rows = self._db.execute("SELECT id, path, length, task, family, split FROM episodes").fetchall()
        report.episodes = len(rows)
        catalogued = set()
        for episode_id, rel, length, task, family, split in rows:
            catalogued.add(rel)
            if family == "heldout" and split == "train":
                report.heldout_in_train.append(episode_id)
            p = self.abspath(rel)
            if not p.exists():
                report.missing.append((episode_id, rel))
                continue
            try:
                episode = read_episode(p)
            except CorruptEpisodeError as e:
                report.corrupt.append((episode_id, rel, e.reason))
                continue
            if episode.length != length:
                report.length_mismatch.append((episode_id, rel, length, episode.length))
            if episode.metadata.get("task") != task:
                report.task_mismatch.append((episode_id, rel, task, str(episode.metadata.get("task"))))
        for p in sorted(self.root.rglob("*")):
            if not p.is_file():
                continue
            rel = p.relative_to(self.root).as_posix()
            if is_temp_file(p):
                report.temp_files.append(rel)
            elif p.suffix == SUFFIX:
                report.files += 1
                if rel not in catalogued:
                    try:
                        read_episode(p)
                        report.uncatalogued.append(rel)
                    except CorruptEpisodeError as e:
                        report.corrupt.append((None, rel, e.reason))
        return report


def _clean_note(text: str) -> str:
    """One line of note text: whitespace collapsed, non-empty, at most :data:`MAX_NOTE_CHARS`."""
    if not isinstance(text, str):
        raise ValueError(f"a note is text, got {type(text).__name__}")
    line = " ".join(text.split())
    if not line:
        raise ValueError("a note must not be empty")
    if len(line) > MAX_NOTE_CHARS:
        raise ValueError(f"a note holds at most {MAX_NOTE_CHARS} characters, this one {len(line)}")
    if line.startswith(FLAG_PREFIX.strip()):
        raise ValueError(f"notes starting with {FLAG_PREFIX.strip()!r} are flags: use set_flag")
    return line


def _append_line(notes: str, line: str) -> str:
    return f"{notes}\n{line}" if notes else line


class _Tx:
    """``BEGIN IMMEDIATE`` ... ``COMMIT`` (``ROLLBACK`` on error) on an autocommit connection."""

    def __init__(self, db: sqlite3.Connection) -> None:
        self.db = db

    def __enter__(self) -> sqlite3.Connection:
        self.db.execute("BEGIN IMMEDIATE")
        return self.db

    def __exit__(self, exc_type: type | None, *exc: object) -> None:
        self.db.execute("COMMIT" if exc_type is None else "ROLLBACK")


# --------------------------------------------------------------------------- labels the detector disputes
def mislabelled_episodes(catalog: Catalog) -> list[int]:
    """Ids of episodes whose catalog label disagrees with the simulator's success detector (App. G): its verdict
    is each episode file's metadata ``detector_success`` (episodes without one are skipped). Exercise 2.2's reference.
    """
    from bcz_lib.episodes import read_metadata

    ids = []
    for episode_id, path, label in catalog.query("SELECT id, path, success FROM episodes ORDER BY id"):
        verdict = read_metadata(catalog.abspath(path)).get("detector_success")
        if verdict is not None and bool(verdict) != bool(label):
            ids.append(int(episode_id))
    return ids
