"""``ilc-opt identify``: fit a problem's model parameters to logged trials (the command layer).

::

    ilc-opt identify PROBLEM --trial LOG [--trial LOG ...] --out PARAMS.json
                     [--set key=value ...] [the log-reading options of ``update``]

Reads every log as ``ilc-opt update`` does, fits the parameters the problem declares
(:func:`ilc_opt.io.logs.identify.identify_from_logs`), prints each estimate with its standard
deviation against its prior (and why a parameter was kept at its prior), and writes the
parameter file ``--set model_from=PARAMS.json`` starts a model from.
"""

from __future__ import annotations

import argparse
from typing import Any

from .update import add_log_reading_options, log_reading

__all__ = ["add_identify_parser", "cmd_identify"]


def add_identify_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``identify`` subcommand to ``subparsers``."""
    idf = subparsers.add_parser("identify",
                                help="fit the model's parameters to logged trials")
    idf.add_argument("problem")
    idf.add_argument("--trial", required=True, action="append",
                     help="logged trial (repeatable, oldest first): CSV, PX4 ULog or ROS 2 bag")
    idf.add_argument("--out", required=True, help="parameter file to write (JSON)")
    idf.add_argument("--set", dest="settings", action="append", default=[],
                     metavar="KEY=VALUE")
    add_log_reading_options(idf)
    return idf


def cmd_identify(args: argparse.Namespace) -> int:
    """Run ``ilc-opt identify`` (see the module docstring)."""
    from ..io._atomic import check_not_input, check_output_file
    from ..io.logs.identify import identify_from_logs, write_parameters
    from ..problems.problem import parse_settings, resolve_problem
    from .loading import load_problem

    path = resolve_problem(args.problem)
    reading = log_reading(args)
    inputs = {**{f"the trial log {t}": t for t in args.trial}, "the problem file": path,
              "the applied input": reading.applied, "the flight record": reading.flight}
    check_not_input(args.out, inputs, option="--out")
    check_output_file(args.out, "--out")
    problem = load_problem(path, parse_settings(args.settings))
    fit = identify_from_logs(problem, args.trial, reading)
    reasons = {u.label: u.reason for u in fit.unidentified}
    for lab, v, sd, pr in zip(fit.labels, fit.values, fit.std, fit.prior, strict=True):
        how = f"kept at its prior: {reasons[lab]}" if lab in reasons else f"± {sd:.3g}"
        print(f"{lab:>14} = {v:.6g}  {how}  (prior {pr:.6g})")
    print(f"fit of {fit.trials} trial(s), {len(fit.channels)} channel(s), condition "
          f"{fit.condition:.3g}, {fit.iterations} iteration(s)")
    write_parameters(args.out, fit, problem=problem.name, sources=args.trial)
    print(f"wrote {args.out} (start a model from it: --set model_from={args.out})")
    return 0
