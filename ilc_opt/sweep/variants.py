"""Sweep variants: expansion of a grid times seeds into runs, and their stable ids."""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .errors import SweepError

__all__ = ["Variant", "problem_defaults", "expand_variants", "variant_key", "format_value",
           "convert_value"]


def format_value(value: Any) -> str:
    """Canonical text of a setting value (stable across CLI strings and Python values)."""
    if isinstance(value, bool) or value is None:
        return str(value)
    if isinstance(value, float | np.floating):
        return repr(float(value))
    if isinstance(value, int | np.integer):
        return str(int(value))
    if isinstance(value, tuple | list):
        return "(" + ";".join(format_value(v) for v in value) + ")"
    return str(value)


def variant_key(values: Mapping[str, Any]) -> str:
    """``"k1=v1,k2=v2"`` with the keys sorted (``""`` for a sweep without a grid)."""
    return ",".join(f"{k}={format_value(values[k])}" for k in sorted(values))


@dataclass(frozen=True)
class Variant:
    """One run of a sweep: the grid values and the seed (``None`` if not swept)."""

    values: Mapping[str, Any]
    seed: int | None

    @property
    def key(self) -> str:
        """The variant without the seed (the group aggregated over seeds)."""
        return variant_key(self.values)

    @property
    def id(self) -> str:
        """Stable row id: sorted ``key=value`` pairs plus the seed."""
        return self.key if self.seed is None else f"{self.key}|seed={self.seed}"

    def settings(self, fixed: Mapping[str, Any]) -> dict[str, Any]:
        """The ``build(**overrides)`` of this run."""
        out = {**fixed, **self.values}
        if self.seed is not None:
            out["seed"] = self.seed
        return out


def problem_defaults(path: str | Path) -> dict[str, Any]:
    """The settings a problem file accepts: its ``DEFAULTS`` (else ``build().settings``)."""
    from ..problems.problem import build_problem, load_problem_module

    module = load_problem_module(path)
    defaults = getattr(module, "DEFAULTS", None)
    if isinstance(defaults, Mapping):
        return dict(defaults)
    return dict(build_problem(path).settings or {})


def convert_value(defaults: Mapping[str, Any], key: str, value: Any) -> Any:
    """``value`` of setting ``key`` converted like a ``--set`` value (to the default's type)."""
    from ..problems.problem import apply_settings

    return apply_settings(defaults, {key: value})[key]


def expand_variants(
    defaults: Mapping[str, Any],
    grid: Mapping[str, Sequence[Any]],
    seeds: int | Sequence[int] = 1,
    settings: Mapping[str, Any] | None = None,
) -> tuple[list[Variant], dict[str, list[Any]], dict[str, Any]]:
    """Check and expand a sweep into its runs.

    Parameters
    ----------
    defaults : the problem's settings (:func:`problem_defaults`).
    grid : ``{key: [values]}``; values are strings (converted like ``--set``) or values.
    seeds : number of seeds ``K`` (``seed, seed+1, ...`` from the fixed or default seed)
        or an explicit list of seeds.
    settings : fixed settings of every run.

    Returns
    -------
    variants : the runs, grid-major (Cartesian product in the grid's key order), seed-minor.
    grid : the converted grid.
    fixed : the converted fixed settings.
    """
    fixed = {k: convert_value(defaults, k, v) for k, v in dict(settings or {}).items()}
    typed: dict[str, list[Any]] = {}
    for key, values in grid.items():
        if isinstance(values, str | bytes) or not isinstance(values, Iterable):
            values = [values]
        values = list(values)
        if not values:
            raise SweepError(f"--grid {key}: no values")
        if key in fixed:
            raise SweepError(f"--grid {key} is also fixed by --set {key}=...; give it once")
        conv = [convert_value(defaults, key, v) for v in values]
        texts = [format_value(v) for v in conv]
        dup = sorted({t for t in texts if texts.count(t) > 1})
        if dup:
            raise SweepError(f"--grid {key}: repeated value(s) {dup}")
        typed[key] = conv
    if isinstance(seeds, int | np.integer):
        count = int(seeds)
        if count < 1:
            raise SweepError(f"--seeds: must be >= 1, got {count}")
        if "seed" not in defaults:
            if count > 1:
                raise SweepError(f"--seeds {count}: the problem has no 'seed' setting; "
                                 f"known settings: {sorted(defaults)}")
            seed_list: list[int | None] = [None]
        elif "seed" in typed:
            if count > 1:
                raise SweepError(f"--seeds {count} and --grid seed=...: give the seeds once")
            seed_list = [None]
        else:
            base = int(fixed.pop("seed", defaults["seed"]))
            seed_list = list(range(base, base + count))
    else:
        seed_list = [int(s) for s in seeds]
        if not seed_list:
            raise SweepError("seeds: empty list")
        if len(set(seed_list)) != len(seed_list):
            raise SweepError(f"seeds: repeated seeds in {seed_list}")
        if "seed" not in defaults or "seed" in typed:
            raise SweepError("seeds: a seed list needs a problem 'seed' setting not in the grid")
        fixed.pop("seed", None)
    keys = list(typed)
    variants = [Variant(dict(zip(keys, combo, strict=True)), seed)
                for combo in itertools.product(*(typed[k] for k in keys))
                for seed in seed_list]
    return variants, typed, fixed
