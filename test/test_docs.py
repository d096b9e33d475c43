"""The documentation: the site builds with every internal link and heading anchor resolved,
and what the code and message definitions point to exists."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).parent.parent


@pytest.mark.ros
def test_the_site_builds_without_a_warning(tmp_path):
    """``scripts/docs.sh``'s build (Sphinx + MyST, -W): a broken link, a missing heading
    anchor or a docstring autodoc cannot read fails it."""
    pytest.importorskip("myst_parser")
    run = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b",
                          "html", "-c", "docs", ".", str(tmp_path / "html")], cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-4000:]
    assert (tmp_path / "html" / "docs" / "locomotive.html").exists()
    start = re.search(r"start page `build/docs/([\w/.]+)`", (ROOT / "README.md").read_text())
    assert start and (tmp_path / "html" / start.group(1)).exists(), "the README's start page"


def test_every_page_of_the_site_has_its_own_title():
    """The site's navigation lists each page by its H1: no two alike (eleven campaign pages
    were all "Peak-flag and accuracy campaign"), and no page repeats its H1 as its first
    section."""
    index = (ROOT / "docs" / "index.md").read_text()
    pages = [ROOT / "docs" / f"{name}.md" for name in
             re.findall(r"^([\w./-]+)$", index, re.M) if (ROOT / "docs" / f"{name}.md").exists()]
    assert len(pages) > 20
    titles = {}
    for page in pages:
        headings = [line for line in page.read_text().splitlines() if line.startswith("#")]
        title = headings[0].lstrip("# ").strip()
        assert title not in titles, f"{page} and {titles[title]}: {title!r}"
        titles[title] = page
        first = next((h.lstrip("# ").strip() for h in headings[1:] if h.startswith("## ")), "")
        assert first != title, f"{page}: its first section repeats the title"


@pytest.mark.ros
def test_the_site_build_sees_a_broken_link(tmp_path):
    """The check itself: with the site's configuration, a page with a broken heading anchor
    and one with a link to a missing page fail the build (a two-page copy)."""
    pytest.importorskip("myst_parser")
    import shutil
    copy = tmp_path / "src"
    (copy / "docs").mkdir(parents=True)
    shutil.copy(ROOT / "docs" / "conf.py", copy / "docs" / "conf.py")
    (copy / "docs" / "index.md").write_text("# Start\n\n```{toctree}\npage\n```\n\n"
                                            "See [the page](page.md#no-such-heading).\n")
    (copy / "docs" / "page.md").write_text("# Page\n\n## A heading\n\n"
                                           "See [a page](missing.md).\n")
    run = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b",
                          "html", "-c", "docs", ".", str(tmp_path / "html")], cwd=copy,
                         capture_output=True, text=True, timeout=300)
    assert run.returncode != 0
    assert "no-such-heading" in run.stderr and "missing.md" in run.stderr


def test_documentation_names_what_the_package_has():
    """Drift: the executables count ``ros2 pkg executables`` lists (setup.py's entry points),
    and every docs page (and quoted section) the code and message definitions point to."""
    from pathlib import Path

    root = Path(__file__).parent.parent
    setup_page = (root / "docs" / "setup.md").read_text()
    entry_points = re.findall(r'"([\w-]+) = [\w.]+:\w+"', (root / "setup.py").read_text())
    words = {9: "nine", 10: "ten", 11: "eleven", 12: "twelve", 13: "thirteen", 14: "fourteen",
             15: "fifteen"}
    assert f"lists the {words[len(entry_points)]} executables" in setup_page
    sources = [*(root / "msg_defs" / "msg").glob("*.msg"), *root.glob("adhesion_*/**/*.py")]
    for source in sources:
        text = " ".join(source.read_text().split())
        for page, section in re.findall(r'(docs/[\w-]+\.md)(?: "([^"]+)")?', text):
            assert (root / page).exists(), f"{source.name} points to a missing {page}"
            headings = {line.lstrip("#").strip() for line in
                        (root / page).read_text().splitlines() if line.startswith("#")}
            assert not section or any(h.startswith(section) for h in headings), \
                f"{source.name}: {page} \"{section}\""


def test_every_executable_has_its_line_in_the_cli_reference():
    """docs/cli.md names every console script of setup.py (what ``ros2 pkg executables``
    lists), and no other."""
    entry_points = set(re.findall(r'"([\w-]+) = [\w.]+:\w+"', (ROOT / "setup.py").read_text()))
    named = set(re.findall(r"^\| `([\w-]+)` \|", (ROOT / "docs" / "cli.md").read_text(), re.M))
    assert named == entry_points
