"""Sphinx configuration of the documentation site (``make docs``).

Sphinx with MyST and furo, the stack of Gymnasium's and PettingZoo's sites: the pages are the
Markdown files of this folder, the docstrings are reStructuredText with Google-style sections
(autodoc + napoleon), and the task pages are generated from the task registry and the env
classes by ``docs/_scripts/gen_pages.py`` before each build. ``-W`` makes every warning,
a broken cross-reference included, an error.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

project = "tdoa-swarm"
author = "the tdoa-swarm authors"
copyright = "2026, the tdoa-swarm authors"

extensions = ["myst_parser", "sphinx.ext.autodoc", "sphinx.ext.napoleon"]
source_suffix = {".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "_scripts", "pso_benchmark.md"]
html_theme = "furo"
html_title = "tdoa-swarm"
myst_heading_anchors = 3
myst_enable_extensions = ["dollarmath"]
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_type_aliases = {"ArrayLike": "ArrayLike", "FloatArray": "FloatArray"}
"""numpy.typing.ArrayLike shown by its name, not expanded into the union it stands for."""
napoleon_google_docstring = True
napoleon_numpy_docstring = False
suppress_warnings = ["myst.header"]  # results pages keep their section levels as they were written
