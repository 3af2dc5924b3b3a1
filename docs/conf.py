"""Sphinx configuration of afismc's documentation (``make docs``; CI builds it with warnings as errors)."""

from __future__ import annotations

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))

project = "afismc"
author = "afismc's developers"
copyright = "2026, afismc's developers"
from afismc import __version__ as release  # noqa: E402

extensions = ["myst_parser", "sphinx.ext.autodoc", "sphinx.ext.mathjax", "sphinx.ext.viewcode",
              "experiment_reference"]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build", "generated/README.md"]
myst_enable_extensions = ["dollarmath", "colon_fence"]
myst_heading_anchors = 3
autodoc_member_order = "bysource"
autodoc_default_options = {"members": True, "show-inheritance": False}
# the docstrings are written for readers of the source as well: keep their own layout
autodoc_typehints = "none"
html_theme = "furo"
html_title = f"afismc {release}"
# the committed reports link to their data files (claims.md, readings.json) beside them, which the
# site does not host: those links render as text
suppress_warnings = ["myst.header", "myst.xref_missing"]

_ABS = re.compile(r"(?<![\\|`])\|(?=[^\s|])([^|\n`]*?[^\s|\\])\|(?![|`_])")


def _literal_bars(app, what, name, obj, options, lines):
    """Docstrings write |e| for a magnitude, which reStructuredText reads as a substitution: escape
    the bars outside table rows (lines starting with | or +)."""
    for i, line in enumerate(lines):
        if not line.lstrip().startswith(("|", "+")):
            lines[i] = _ABS.sub(lambda m: "\\|" + m.group(1) + "\\|", line)


def setup(app):
    app.connect("autodoc-process-docstring", _literal_bars)
