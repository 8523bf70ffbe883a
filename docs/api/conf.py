"""Sphinx configuration of the API reference (built from the docstrings).

Build it from the repository root with warnings as errors::

    .venv/bin/python -m sphinx -W --keep-going -b html docs/api docs/api/_build/html

autosummary walks the packages ``cellsheet`` and ``cellsheet_rules`` recursively and writes
one page per module into ``generated/`` at build time, so a new or renamed module appears in
the reference by itself; nothing in this folder lists modules by hand.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
# the source tree, so that the reference shows this checkout's docstrings even without an
# editable install (the built-in rules live under plugins/)
sys.path[:0] = [str(ROOT), str(ROOT / "plugins")]

project = "cellsheet"
copyright = "the cellsheet authors"
try:
    from importlib.metadata import version as _version

    release = _version("cellsheet")
except Exception:  # pragma: no cover - docs built from a tree that is not installed
    release = ""

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
    "sphinx.ext.viewcode",
]

templates_path = ["_templates"]
exclude_patterns = ["_build"]

autosummary_generate = True
autosummary_imported_members = False
autodoc_default_options = {
    "members": True,
    "show-inheritance": True,
    "member-order": "bysource",
}
autodoc_typehints = "description"
autodoc_typehints_format = "short"
autodoc_preserve_defaults = True
autoclass_content = "both"
napoleon_google_docstring = True
napoleon_numpy_docstring = True

html_theme = "alabaster"
html_title = f"cellsheet {release} API reference"


# The docstrings are plain text first (``help()``, an editor's tooltip) and write an absolute
# value or a norm the way one would on paper: |v_i|, |x - p|, <|γ6|>. reST reads |...| as a
# substitution reference, which does not exist. Outside inline literals, literal blocks, grid
# tables and line blocks, a '|' is therefore escaped before the docstring is parsed: it stays a
# bar on the page and the source keeps its plain-text notation.
_LITERAL = re.compile(r"(``.+?``)")


def _escape_bars(line: str) -> str:
    start = line.lstrip()
    if "|" not in line or start == "|" or start.startswith(("| ", "+-", "+=")):
        return line
    parts = _LITERAL.split(line)
    return "".join(p if i % 2 else p.replace("|", r"\|") for i, p in enumerate(parts))


def _plain_bars(app, what, name, obj, options, lines):
    literal_indent = None  # indent of the paragraph that opened a literal block with '::'
    for i, line in enumerate(lines):
        indent = len(line) - len(line.lstrip())
        if literal_indent is not None:
            if not line.strip() or indent > literal_indent:
                continue
            literal_indent = None
        lines[i] = _escape_bars(line)
        if line.rstrip().endswith("::"):
            literal_indent = indent


def setup(app):
    app.connect("autodoc-process-docstring", _plain_bars)
