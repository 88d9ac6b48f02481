"""Sphinx configuration of the pikempc documentation (``make docs``; nothing is downloaded)."""

from __future__ import annotations

import os
import re

os.environ.setdefault("MPLBACKEND", "Agg")  # the gallery scripts plot headless

import pikempc

project = "pikempc"
author = "the pikempc authors"
copyright = "pikempc authors, MIT licence"
release = pikempc.__version__
version = release

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "numpydoc",
    "sphinx_gallery.gen_gallery",
]
# No intersphinx: the build must not touch the network.

templates_path = ["_templates"]
exclude_patterns = ["_build", "gallery", "**.ipynb_checkpoints"]
root_doc = "index"
default_role = "code"  # `name` in the user guide and in docstrings is inline code

# --- API reference ---------------------------------------------------------------------------
autosummary_generate = True
autosummary_imported_members = True
autodoc_default_options = {"members": True, "member-order": "bysource"}
autodoc_typehints = "none"  # the numpydoc sections carry the types; signatures stay readable
autodoc_inherit_docstrings = True
numpydoc_show_class_members = False  # the class template lists the methods (autodoc :members:)
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
# numpydoc_validation_checks is left unset: tests/test_docstrings.py checks the docstrings

# --- gallery ---------------------------------------------------------------------------------
sphinx_gallery_conf = {
    "examples_dirs": ["gallery"],
    "gallery_dirs": ["auto_examples"],
    # run at build time: the short plot_*.py scripts (gallery/short) and the reproduction pages
    # run_*.py (gallery/reproductions), which run the examples/ studies in their --quick mode
    # (about 75 s in all on 2 cores) and show their figures; run_benchmarks.py only shows how to
    # run the benchmarks (timings, no figures). _reproduction.py is the pages' helper, not a page.
    # sphinx-gallery reruns a page only when the page itself changed: after editing a script of
    # examples/, `make clean` (or delete docs/auto_examples) so that its page runs it again.
    "filename_pattern": re.escape(os.sep) + r"(plot_|run_(?!benchmarks\.py))",
    "ignore_pattern": r"__init__\.py|^_reproduction\.py$",  # matched against the file name
    "download_all_examples": False,
    "remove_config_comments": True,
    "subsection_order": ["gallery/short", "gallery/reproductions"],
    "within_subsection_order": "ExampleTitleSortKey",
    "abort_on_example_error": True,
    "show_memory": False,
    "reset_modules_order": "before",
    "capture_repr": (),
    "image_scrapers": ("matplotlib",),
}

# --- HTML ------------------------------------------------------------------------------------
html_theme = "pydata_sphinx_theme"
html_title = f"pikempc {release}"
html_theme_options = {
    "navigation_with_keys": False,
    "show_toc_level": 2,
    "secondary_sidebar_items": ["page-toc"],
}
html_static_path: list[str] = []
html_show_sourcelink = False
