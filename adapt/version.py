"""The version of ``adapt``, alone in its module.

pyproject.toml reads it from here without running any code, and a module of any layer can
name it without importing the public façade ``adapt/__init__.py``, which sits above every
layer it re-exports."""

__version__ = "0.1.0"
