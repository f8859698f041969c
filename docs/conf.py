"""Sphinx configuration: the user guide (Markdown, MyST) and the API from the docstrings.

Build: ``python -m sphinx -W -b html docs docs/_build`` (tests/test_docs.py builds it with
warnings as errors, so a broken reference or docstring fails the suite)."""

from __future__ import annotations

from importlib import metadata

project = "lvvactl"
author = "the lvvactl engineers"
try:
    release = metadata.version("lvvactl")
except metadata.PackageNotFoundError:   # a source tree never installed
    release = "0+unknown"
version = release
extensions = ["myst_parser", "sphinx.ext.autodoc", "sphinx.ext.napoleon",
              "sphinx.ext.doctest"]
source_suffix = {".md": "markdown"}
exclude_patterns = ["_build", "tuning"]
napoleon_numpy_docstring = True
napoleon_google_docstring = False
autodoc_member_order = "bysource"
autodoc_typehints = "description"
myst_heading_anchors = 3
html_theme = "alabaster"
