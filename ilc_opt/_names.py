"""Identifiers made from user-given names (no numerical imports: the CLI's help loads it)."""

from __future__ import annotations

__all__ = ["group_slug"]


def group_slug(name: str) -> str:
    """A constraint group's name as an identifier (every character but letters and digits
    becomes ``_``): the ``<name>`` of the per-group metrics such as ``active_<name>``.

    >>> group_slug("dock:charger")
    'dock_charger'
    """
    return "".join(c if c.isalnum() else "_" for c in name)
