"""The notebook display (ilc_opt._html): the ``_repr_html_`` tables of a history, a
record, a law update and a problem, escaped, long runs shortened."""

from __future__ import annotations

import re
from html.parser import HTMLParser

import numpy as np

from ilc_opt import LinearModel, NormOptimal, Problem, Reference, SimulatedPlant
from ilc_opt._html import EDGE_ROWS, format_cell, html_fields, html_table
from ilc_opt.core.constraints import SignalBounds
from ilc_opt.core.safety import TrustRegion
from ilc_opt.laws.constrained import ConstrainedNormOptimal


class _Cells(HTMLParser):
    """The caption and the text of every row of a table, checking that tags balance."""

    def __init__(self, page: str) -> None:
        super().__init__()
        self.stack: list[str] = []
        self.rows: list[list[str]] = []
        self.caption = ""
        self.feed(page)
        assert self.stack == [], self.stack

    def handle_starttag(self, tag, attrs):
        self.stack.append(tag)
        if tag == "tr":
            self.rows.append([])
        elif tag in ("td", "th"):
            self.rows[-1].append("")

    def handle_endtag(self, tag):
        assert self.stack.pop() == tag

    def handle_data(self, data):
        if "caption" in self.stack:
            self.caption += data
        elif self.stack and self.stack[-1] in ("td", "th"):
            self.rows[-1][-1] += data


def _model() -> LinearModel:
    return LinearModel([[1.0, 0.1], [0.0, 1.0]], [[0.005], [0.1]], [[1.0, 0.0]], dt=0.1,
                       input_labels=("f",), output_labels=("q",))


def test_tables_escape_their_text_and_show_the_ends_of_long_ones():
    rows = [{"trial": j, "note": "<b>&</b>", "value": 1.0 / (j + 1)} for j in range(12)]
    page = html_table(rows, "a <caption>")
    cells = _Cells(page)
    assert cells.caption == "a <caption>" and "&lt;b&gt;&amp;&lt;/b&gt;" in page
    assert cells.rows[0] == ["trial", "note", "value"]
    shown = [r[0] for r in cells.rows[1:]]
    assert shown[:EDGE_ROWS] == [str(j) for j in range(EDGE_ROWS)]
    assert shown[-EDGE_ROWS:] == [str(j) for j in range(12 - EDGE_ROWS, 12)]
    assert "2 more row(s)" in shown[EDGE_ROWS]
    assert cells.rows[1][2] == format_cell(1.0) and cells.rows[2][2] == "0.5"
    fields = _Cells(html_fields({"a": None, "b": 3}, "f"))
    assert fields.rows == [["a", "-"], ["b", "3"]]


def test_history_and_record_display_their_trials():
    model = _model()
    ref = Reference.full(np.sin(np.linspace(0.0, np.pi, 30))[:, None])
    problem = Problem(name="demo", model=model, plant=SimulatedPlant(model, x0=[0.0, 0.0]),
                      reference=ref, law=NormOptimal(Q=1.0, R=1e-4), trials=12)
    history = problem.run()
    cells = _Cells(history._repr_html_())
    assert cells.caption == repr(history)
    head = cells.rows[0]
    body = [dict(zip(head, r, strict=True)) for r in cells.rows[1:] if len(r) == len(head)]
    assert [b["trial"] for b in body] == ["0", "1", "2", "3", "4", "7", "8", "9", "10", "11"]
    assert body[-1]["error_norm"] == format_cell(history.error_norms[-1])
    rec = _Cells(history[3]._repr_html_())
    assert rec.caption == repr(history[3]) and rec.rows[1][0] == "3"
    page = _Cells(problem._repr_html_())
    fields = dict(page.rows)
    assert page.caption == "Problem 'demo'"
    assert fields["horizon"] == "N=30, dt=0.1 s" and fields["law"] == "noilc"
    assert re.match(r"lti \(nx=2, nu=1, ny=1\)", fields["model"])


def test_law_update_displays_its_groups():
    model = _model()
    ref = Reference.full(np.ones((30, 1)))
    limit = SignalBounds(name="force", labels=("f",), lower=-0.5, upper=0.5, unit="N")
    # the unbounded first step reaches the bound (the protected default stops at half of it)
    law = ConstrainedNormOptimal(Q=1.0, R=1e-6, constraints=[limit],
                                 trust_region=TrustRegion(protect_first=False))
    history = Problem(name="bounded", model=model, plant=SimulatedPlant(model, x0=[0.0, 0.0]),
                      reference=ref, law=law, trials=1).run()
    update = law.resolve()  # the update of the run's last trial, solved again
    cells = _Cells(update._repr_html_())
    assert cells.caption == repr(update)
    assert cells.rows[0] == ["group", "active rows", "predicted violation", "relaxed"]
    row = dict(zip(cells.rows[0], cells.rows[1], strict=True))
    assert row["group"] == "force" and int(row["active rows"]) == update.active_rows["force"]
    assert int(row["active rows"]) > 0 and history.status == "completed"
    assert float(row["predicted violation"]) <= 1e-6
