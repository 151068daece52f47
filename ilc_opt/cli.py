"""Command-line interface (placeholder until the problem runner lands)."""

import sys


def main(argv: list[str] | None = None) -> int:
    print("ilc-opt: not yet implemented", file=sys.stderr)
    return 2
