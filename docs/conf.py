"""Sphinx configuration of the rmvm documentation (MyST Markdown pages, numpydoc API).

Build: ``pip install -e ".[docs]"`` then ``sphinx-build -W -b html docs docs/_build/html``
(warnings are errors, as in CI).
"""

from __future__ import annotations

from rmvm import __version__

project = "rmvm"
author = "rmvm developers"
copyright = "2026, rmvm developers"  # noqa: A001 -- Sphinx's configuration name
version = release = __version__

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.mathjax",
    "numpydoc",
]

source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
root_doc = "index"
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store"]

# MyST: ```{directive} fences, $...$ maths, definition lists, heading anchors
myst_enable_extensions = ["colon_fence", "dollarmath", "deflist"]
myst_heading_anchors = 2  # [text](page.md#a-heading) links

# autodoc / numpydoc
autodoc_member_order = "bysource"
autodoc_typehints = "none"  # the numpydoc Parameters sections state the types
autodoc_default_options = {"members": True, "show-inheritance": False}
numpydoc_show_class_members = False  # members are listed by autodoc, once
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

html_theme = "alabaster"
html_title = f"rmvm {release}"
html_static_path: list[str] = []


def _skip_foreign(app, what, name, obj, skip, options):  # noqa: ANN001, ANN202
    """Leave out what scikit-learn adds to the estimator class (``set_fit_request``, ...):
    its docstrings point into scikit-learn's own documentation."""
    module = getattr(obj, "__module__", None) or ""
    return True if module.startswith("sklearn") else None


def setup(app):  # noqa: ANN001, ANN201
    app.connect("autodoc-skip-member", _skip_foreign)
