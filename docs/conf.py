"""Sphinx configuration of the documentation site (``bash scripts/docs.sh``).

The source directory is the repository root, so the README, the docs/ pages, the changelog
and the measured results/ tables are one site and every link between them is checked;
warnings are errors (``-W``)."""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

project = "adhesion_sensor"
author = "adhesion_sensor maintainers"
copyright = "2026, adhesion_sensor maintainers (Apache-2.0)"
release = "0.1.0"

extensions = ["myst_parser", "sphinx.ext.autodoc", "sphinx.ext.napoleon"]
root_doc = "docs/index"
include_patterns = ["README.md", "CHANGELOG.rst", "docs/*.md", "results/*.md",
                    "results/*/*.md"]
exclude_patterns = ["build", ".venv"]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}

myst_heading_anchors = 4            # [text](page.md#a-heading) links are checked
myst_enable_extensions = ["dollarmath"]
suppress_warnings = ["myst.header"]  # results/ tables are written with an H1 then H3s

autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_mock_imports: list[str] = []

html_theme = "alabaster"
html_title = "adhesion_sensor"
