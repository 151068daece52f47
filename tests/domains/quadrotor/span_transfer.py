"""Helper of the estimation tests: an estimate carried from the first span to the second."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import pytest

from ilc_opt.errors import ValueRangeError
from ilc_opt.estimation import PARAMETERS_FORMAT, ParameterFit, estimate_entry
from ilc_opt.problems.problem import build_problem

SPAN2 = "problems/opl_inspection_span2.py"


def assert_carried_to_span2(name: str, fit: ParameterFit, folder: Path, switch: str,
                            labels: Sequence[str]) -> None:
    """Write ``fit`` (of problem ``name``) as a parameter file in ``folder``: the second
    span refuses it without ``--set switch=on`` (naming ``labels[0]``, a parameter its
    model then lacks) and with it starts its model at the fitted mass and ``labels``."""
    path = folder / "span1.json"
    path.write_text(json.dumps({"format": PARAMETERS_FORMAT, "problem": name,
                                "sources": [], "estimate": estimate_entry(fit)}))
    with pytest.raises(ValueRangeError, match=labels[0]):
        build_problem(SPAN2, model_from=str(path))
    model = build_problem(SPAN2, model_from=str(path), **{switch: "on"}).model
    for lab in ("m", *labels):
        assert model.params()[model.param_labels.index(lab)] == fit.value(lab), lab
