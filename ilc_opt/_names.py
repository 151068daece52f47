"""Identifiers made from user-given names (no numerical imports: the CLI's help loads it)."""

from __future__ import annotations

__all__ = ["group_slug", "active_name", "violation_name"]


def group_slug(name: str) -> str:
    """A constraint group's name as an identifier (every character but letters and digits
    becomes ``_``): the ``<name>`` of the per-group metrics such as ``active_<name>``.

    >>> group_slug("dock:charger")
    'dock_charger'
    """
    return "".join(c if c.isalnum() else "_" for c in name)


def active_name(group: str) -> str:
    """The name of a group's active-row count in a trial's row, ``active_<slug>``."""
    return "active_" + group_slug(group)


def violation_name(group: str) -> str:
    """The name of a group's measured violation in a trial's row, ``violation_<slug>``."""
    return "violation_" + group_slug(group)
