"""Compact HTML tables for the notebook display of results (private module).

The ``_repr_html_`` methods of :class:`~ilc_opt.learning.runner.TrialHistory`,
:class:`~ilc_opt.learning.runner.TrialRecord`, :class:`~ilc_opt.laws.base.LawUpdate` and
:class:`~ilc_opt.problems.problem.Problem` build their tables here, so every object shows
the same cells: ``-`` for a missing value, floats to four significant digits. Every text
is escaped; a long table shows its first and last rows around a row that says how many
are left out.
"""

from __future__ import annotations

import html
from collections.abc import Mapping, Sequence
from typing import Any

__all__ = ["format_cell", "html_table", "html_fields"]

#: rows shown at each end of a longer table
EDGE_ROWS = 5


def format_cell(value: Any) -> str:
    """A table cell: ``-`` for None, floats to 4 significant digits, else ``str``."""
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def _cell(tag: str, value: Any, align: str = "right") -> str:
    return f'<{tag} style="text-align:{align}">{html.escape(format_cell(value))}</{tag}>'


def html_table(rows: Sequence[Mapping[str, Any]], caption: str,
               columns: Sequence[str] | None = None) -> str:
    """An HTML table of ``rows`` (one mapping per row; ``columns`` default: every key, in
    order of first appearance), at most ``2 * EDGE_ROWS`` rows shown, under ``caption``."""
    cols = list(columns) if columns is not None else list(
        dict.fromkeys(k for r in rows for k in r))
    shown: list[Mapping[str, Any] | None] = list(rows)
    if len(rows) > 2 * EDGE_ROWS:
        shown = [*rows[:EDGE_ROWS], None, *rows[-EDGE_ROWS:]]
    head = "".join(_cell("th", c) for c in cols)
    body = []
    for r in shown:
        if r is None:
            left = len(rows) - 2 * EDGE_ROWS
            body.append(f'<tr><td colspan="{max(len(cols), 1)}" style="text-align:center">'
                        f"&#8942; {left} more row(s)</td></tr>")
        else:
            body.append("<tr>" + "".join(_cell("td", r.get(c)) for c in cols) + "</tr>")
    return (f"<table><caption style=\"text-align:left\"><b>{html.escape(caption)}</b>"
            f"</caption><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>")


def html_fields(fields: Mapping[str, Any], caption: str) -> str:
    """A two-column HTML table: one row per field (name, value), under ``caption``."""
    body = "".join(f"<tr>{_cell('th', k, 'left')}{_cell('td', v, 'left')}</tr>"
                   for k, v in fields.items())
    return (f"<table><caption style=\"text-align:left\"><b>{html.escape(caption)}</b>"
            f"</caption><tbody>{body}</tbody></table>")
