"""The library's version (one place: ``pikempc.__version__`` and the files :func:`pikempc.save` writes)."""

__all__ = ["__version__"]

__version__ = "0.1.0"
