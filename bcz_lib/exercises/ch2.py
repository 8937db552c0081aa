"""Chapter 2's exercise graders: SQL over the episode catalog and finding mislabelled demos (paper App. G).

Exercise 2.1 grades a reader's SQL for the success rate per operator against
:data:`SUCCESS_BY_OPERATOR_SQL`; exercise 2.2 a reader's
``find_mislabelled(catalog)`` against
:func:`bcz_lib.catalog.mislabelled_episodes`.
"""

from __future__ import annotations

from typing import Any

from bcz_lib.catalog import Catalog, mislabelled_episodes
from bcz_lib.exercises import Grade, grade

#: Reference answer of exercise 2.1: success rate and episode count per operator, best first.
SUCCESS_BY_OPERATOR_SQL = """
SELECT operator, COUNT(*) AS episodes, AVG(success) AS success_rate
FROM episodes WHERE kind = 'expert'
GROUP BY operator ORDER BY success_rate DESC, operator
"""


def check_success_by_operator(catalog: Catalog, sql: str) -> Grade:
    """Grade a reader's SQL for "success rate and episode count per operator, best first" (exercise 2.1)."""
    name = "SQL: success per operator"
    if not sql or not sql.strip():
        return Grade(name, False, "not attempted yet: write your query in the string.")
    try:
        got = catalog.query(sql)
    except Exception as error:  # a reader's SQL error is reported, never raised
        return Grade(name, False, f"the query failed: {error}")
    expected = catalog.query(SUCCESS_BY_OPERATOR_SQL)
    rows = [tuple(round(v, 6) if isinstance(v, float) else v for v in r[:3]) for r in got]
    want = [tuple(round(v, 6) if isinstance(v, float) else v for v in r) for r in expected]
    if len(got.columns) < 3:
        return Grade(name, False, f"return three columns (operator, episodes, success rate); you return {got.columns}.")
    if sorted(rows, key=str) != sorted(want, key=str):
        return Grade(name, False, f"your rows {rows[:3]}... differ from the expected {want[:3]}... "
                                  "Hint: GROUP BY operator, COUNT(*), AVG(success), expert episodes only.")
    if rows != want:
        return Grade(name, False, "right numbers, wrong order: best success rate first (ties by operator name).")
    return Grade(name, True, f"{len(rows)} operators, in the right order.")


def check_mislabelled(catalog: Catalog, answer: Any) -> Grade:
    """Grade a reader's ``find_mislabelled(catalog) -> list of ids`` (exercise 2.2)."""
    return grade("finding the mislabelled episodes", lambda c: sorted(int(i) for i in answer(c)),
                 mislabelled_episodes, [(catalog,)], describe=lambda c: "the chapter's catalog",
                 hint="compare each episode's catalog `success` with `detector_success` in its file's metadata "
                      "(bcz_lib.episodes.read_metadata).")


__all__ = ["SUCCESS_BY_OPERATOR_SQL", "check_mislabelled", "check_success_by_operator"]
