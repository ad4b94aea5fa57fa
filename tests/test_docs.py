"""The README and the documentation site: generated tables up to date, links that resolve, and
a strict MkDocs build that needs no network.

Nothing here writes into the repository: the tables are computed and compared, the site is
built into a temporary folder.
"""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("readme_tables", ROOT / "tools/readme_tables.py")
readme_tables = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(readme_tables)

FENCE = re.compile(r"^ {0,3}(```|~~~).*?^ {0,3}\1", re.S | re.M)
INLINE_CODE = re.compile(r"`[^`\n]*`")
LINK = re.compile(r"!?\[[^\]\n]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")


def pages() -> list[Path]:
    """The README, every page of docs/ and the index of results/ with its folders' notes."""
    return [*readme_tables.pages(), ROOT / "results/README.md",
            *sorted((ROOT / "results").glob("*/README.md"))]  # fmt: skip


def links(text: str) -> list[str]:
    """The targets of a Markdown text's links and images, outside code."""
    return LINK.findall(INLINE_CODE.sub("", FENCE.sub("", text)))


def broken_links(page: Path, text: str | None = None) -> list[str]:
    """Relative link and image targets of ``page`` that name no file or folder (anchors are
    left to the site's build)."""
    text = page.read_text() if text is None else text
    out = []
    for target in links(text):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target, re.I) or target.startswith("#"):
            continue  # a URL (http:, mailto:) or an anchor on the same page
        path = target.split("#", 1)[0].split("?", 1)[0]
        if not (page.parent / path).exists():
            out.append(target)
    return out


@pytest.mark.parametrize("page", readme_tables.pages(), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_marked_table_is_what_its_results_give(page):
    text = page.read_text()
    new, missing = readme_tables.render(text)
    assert not missing, f"{page.name}: no results for {missing}"
    assert new == text, f"{page.name}: a table differs from results/; run `make readme`"


def test_a_table_edited_by_hand_is_found():
    page = ROOT / "docs/results.md"
    text = page.read_text()
    start = text.index("<!-- table:results/resample -->")
    cell = text.index("| 0.0021 |", start)
    edited = text[:cell] + "| 0.0020 |" + text[cell + len("| 0.0021 |") :]
    new, _ = readme_tables.render(edited)
    assert new != edited and new == text


def test_every_page_names_its_tables_and_the_site_has_every_page():
    names = {p.name for p in (ROOT / "docs").glob("*.md")}
    for page in ("index.md", "getting-started.md", "playground.md", "api.md", "benchmark.md",
                 "results.md", "estimator.md", "residual.md", "robustness.md", "speed.md",
                 "training.md", "scale.md", "design.md", "gaps.md", "changelog.md"):  # fmt: skip
        assert page in names, page
        assert f" {page}" in (ROOT / "mkdocs.yml").read_text(), f"{page} is not in the nav"
    assert len((ROOT / "README.md").read_text().splitlines()) <= 200


def test_no_loose_file_at_the_top_of_results_and_every_folder_says_its_command():
    tracked = subprocess.run(["git", "ls-files", "results"], cwd=ROOT, capture_output=True,
                             text=True, check=True).stdout.split()  # fmt: skip
    if not tracked:
        pytest.skip("not a git checkout")
    top = {Path(f).parts[1] for f in tracked}
    loose = [t for t in top if (ROOT / "results" / t).is_file() and t != "README.md"]
    assert not loose, f"loose files at the top of results/: {loose}"
    for folder in sorted(t for t in top if (ROOT / "results" / t).is_dir()):
        note = ROOT / "results" / folder / "README.md"
        assert note.is_file(), f"results/{folder} has no README.md"
        assert "```" in note.read_text(), f"results/{folder}/README.md states no command"
        assert f"`{folder}/`" in (ROOT / "results/README.md").read_text(), folder


@pytest.mark.parametrize("page", pages(), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_and_image_resolves(page):
    assert not broken_links(page), f"{page.relative_to(ROOT)}: {broken_links(page)}"


def test_a_broken_link_is_found_and_code_is_not_a_link(tmp_path):
    (tmp_path / "there.md").write_text("x")
    page = tmp_path / "page.md"
    text = (
        "[ok](there.md#a) [url](https://example.org) [gone](missing.md) ![img](gone.png)\n"
        "`[code](nope.md)`\n```\n[fenced](nope2.md)\n```\n[anchor](#here)\n"
    )
    assert broken_links(page, text) == ["missing.md", "gone.png"]


def test_the_site_builds_strict_and_offline(tmp_path):
    if importlib.util.find_spec("mkdocs") is None or importlib.util.find_spec("material") is None:
        pytest.skip("mkdocs or mkdocs-material is not installed (pip install -e '.[docs]')")
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    r = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "s")],
        cwd=ROOT, capture_output=True, text=True, env=env, timeout=600,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-4000:]
    index = (tmp_path / "s/index.html").read_text()
    assert "fonts.googleapis" not in index and "fonts.gstatic" not in index
    for figure in ("results/estimator-horizon/horizon.png", "results/residual-training/stages.png"):
        assert (tmp_path / "s" / figure).is_file(), figure


def test_the_candidate_table_is_what_its_runs_and_the_shipped_tables_give():
    """results/fusion-select/results.md is tools/candidate_table.py's output over its runs and
    the shipped tables' rows (a rerun of `make eval` that moves a shipped row shows here)."""
    spec = importlib.util.spec_from_file_location("candidate_table",
                                                  ROOT / "tools/candidate_table.py")  # fmt: skip
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    folder = ROOT / "results/fusion-select"
    tables = sorted(p.parent.name for p in folder.glob("*/results.json") if p.parent.name != "hand")
    got = tool.table("drrl-nominal-select", folder, tables)
    want = (folder / "results.md").read_text().splitlines()
    assert sorted(got.splitlines()[2:]) == sorted(want[2:]) and got.splitlines()[0] == want[0]
    with pytest.raises(ValueError, match="no such results file"):
        tool.table("drrl-nominal-select", folder, ["hand"])  # (no shipped table of that name)
