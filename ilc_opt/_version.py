"""The toolkit's version (one place: the package root and exports read it)."""

__all__ = ["__version__"]

__version__ = "0.1.0"
