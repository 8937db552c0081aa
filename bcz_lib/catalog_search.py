"""Searching the episode catalog with one read-only SQL statement (chapter 2; paper App. G).

BC-Z's data browser made episodes "searchable via SQL" (App. G). :func:`run_search`
runs one statement over the catalog (tables ``episodes`` and ``edits``) on its
read-only connection, with a row limit (:data:`ROW_LIMIT`) and a time limit
(:data:`TIME_LIMIT_S`): a write, several statements, or a statement that runs
too long is refused and changes nothing, and every error comes back as a
message with its HTTP status (403 refused, 400 otherwise), never as an
exception. :func:`example_queries` are the saved searches, written for the
catalog at hand (its most frequent failing task and operator). The search page
of ``bcz browse`` (:mod:`bcz_lib.browse`) shows the result, linking every
``id`` / ``episode_id`` cell (:data:`ID_COLUMNS`) to its episode.
"""

from __future__ import annotations

import sqlite3
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

from bcz_lib.catalog import Catalog, QueryTimeoutError, ReadOnlyQueryError, Rows

ROW_LIMIT = 500  # rows a search shows at most
TIME_LIMIT_S = 2.0  # a search running longer is stopped
MAX_SQL_CHARS = 10_000
ID_COLUMNS = ("id", "episode_id")  # result columns whose values link to an episode page


@dataclass
class SearchResult:
    """What the search page shows: rows, or an error message with its HTTP status."""

    sql: str
    rows: Rows | None = None
    error: str | None = None
    status: int = 200
    elapsed_ms: float = 0.0
    link_columns: list[int] = field(default_factory=list)


def episode_filter(kind: str | list[str], *, success: bool | None = None, split: str | list[str] | None = None,
                   tasks: list[str] | None = None, failed_kinds: Sequence[str] = ()) -> tuple[str, list]:
    """The ``WHERE`` condition and its parameters that select episodes by kind, success, split and task sentence.

    ``kind`` and ``split`` are one value or several; ``None`` (success, split, tasks) selects any.
    ``failed_kinds``: with ``success=True``, episodes of these kinds are taken whatever their success
    (HG-DAgger's take-overs are corrections however the episode ended).
    The one query builder of the training sets (:mod:`bcz_lib.dataset`) and the video sets
    (:mod:`bcz_lib.video_encoder`).
    """
    where: list[str] = []
    params: list = []

    def one_of(column: str, values: str | list[str]) -> None:
        values = [values] if isinstance(values, str) else list(values)
        where.append(f"{column} IN ({', '.join('?' * len(values))})")
        params.extend(values)

    one_of("kind", kind)
    failed_kinds = [failed_kinds] if isinstance(failed_kinds, str) else list(failed_kinds)
    if success is not None:
        if success and failed_kinds:
            where.append(f"(success = 1 OR kind IN ({', '.join('?' * len(failed_kinds))}))")
            params.extend(failed_kinds)
        else:
            where.append("success = ?")
            params.append(int(bool(success)))
    if split is not None:
        one_of("split", split)
    if tasks is not None:
        one_of("task", tasks)
    return " AND ".join(where), params


def _sql_literal(text: str) -> str:
    return "'" + text.replace("'", "''") + "'"


def _most_common(cat: Catalog, column: str, where: str = "1") -> str | None:
    rows = cat.query(f"SELECT {column} FROM episodes WHERE {column} IS NOT NULL AND {where} "
                     f"GROUP BY {column} ORDER BY COUNT(*) DESC, {column} LIMIT 1")
    return str(rows[0][0]) if rows else None


def example_queries(cat: Catalog) -> dict[str, tuple[str, str]]:
    """Saved queries: ``{name: (title, sql)}``; the task and operator are this catalog's most frequent."""
    task = _most_common(cat, "task", "success = 0") or _most_common(cat, "task") or "pick up the ceramic cup"
    operator = _most_common(cat, "operator") or "ada"
    return {
        "recent": ("Latest episodes", "SELECT id, task, kind, operator, success, length, interventions, split\n"
                                      "FROM episodes ORDER BY id DESC LIMIT 50"),
        "failed": (f"Failed episodes of '{task}'", "SELECT id, operator, robot, length, notes FROM episodes\n"
                                                   f"WHERE success = 0 AND task = {_sql_literal(task)} ORDER BY id"),
        "operator": (f"Episodes of operator '{operator}'", "SELECT id, task, success, length FROM episodes\n"
                                                          f"WHERE operator = {_sql_literal(operator)} ORDER BY id"),
        "longest": ("Longest demonstrations", "SELECT id, task, operator, length, success FROM episodes\n"
                                              "ORDER BY length DESC, id LIMIT 20"),
        "interventions": ("Most interventions (HG-DAgger take-overs)",
                          "SELECT id, task, kind, interventions, length, success FROM episodes\n"
                          "ORDER BY interventions DESC, id LIMIT 20"),
        "per-task": ("Success rate per task", "SELECT task, COUNT(*) AS episodes, AVG(success) AS success_rate,\n"
                                              "       AVG(length) AS mean_length\n"
                                              "FROM episodes GROUP BY task ORDER BY success_rate"),
        "flagged": ("Flagged episodes", "SELECT id, task, success, notes FROM episodes\n"
                                        "WHERE notes LIKE '%flag: %' ORDER BY id"),
        "edits": ("Re-annotation log", "SELECT edit_id, episode_id, field, old_value, new_value, edited_at, undone\n"
                                       "FROM edits ORDER BY edit_id DESC LIMIT 50"),
    }


def run_search(cat: Catalog, sql: str, *, max_rows: int = ROW_LIMIT, timeout_s: float = TIME_LIMIT_S) -> SearchResult:
    """Run one read-only statement with row and time limits; errors become a message, never an exception."""
    result = SearchResult(sql=sql)
    if not sql.strip():
        result.error, result.status = "the query is empty: write one SELECT statement", 400
        return result
    if len(sql) > MAX_SQL_CHARS:
        result.error, result.status = f"the query is {len(sql)} characters long; the limit is {MAX_SQL_CHARS}", 400
        return result
    start = time.perf_counter()
    try:
        result.rows = cat.query(sql, max_rows=max_rows, timeout_s=timeout_s)
    except ReadOnlyQueryError as e:
        result.error, result.status = f"refused, nothing was changed: {e}", 403
    except QueryTimeoutError as e:
        result.error, result.status = f"{e} (limit {timeout_s:g} s): add a WHERE or a LIMIT", 400
    except (sqlite3.Error, ValueError, OverflowError) as e:
        result.error, result.status = f"SQL error: {e}", 400
    result.elapsed_ms = 1000 * (time.perf_counter() - start)
    if result.rows is not None:
        result.link_columns = [i for i, c in enumerate(result.rows.columns) if c.lower() in ID_COLUMNS]
    return result


__all__ = ["ID_COLUMNS", "MAX_SQL_CHARS", "ROW_LIMIT", "SearchResult", "TIME_LIMIT_S", "episode_filter",
           "example_queries", "run_search"]
