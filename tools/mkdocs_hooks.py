"""MkDocs hooks of the documentation site (mkdocs.yml): the figures and files of results/
that the pages link to, served from the one copy in results/.

A page links a result as ``../results/DIR/FILE`` (a path that resolves from docs/ on disk
and on a forge's file view); the site has no folder above docs/, so the linked files are
added under ``results/`` and the links rewritten to point there.
"""

from __future__ import annotations

import re
from pathlib import Path

from mkdocs.structure.files import File, Files

ROOT = Path(__file__).resolve().parents[1]
RESULT_LINK = re.compile(r"\]\(\.\./results/([^)#\s]+)")


def on_files(files: Files, config) -> Files:
    """Add every file under results/ that a page links to (never a page of its own)."""
    linked: set[str] = set()
    for page in Path(config["docs_dir"]).glob("*.md"):
        linked.update(RESULT_LINK.findall(page.read_text()))
    for rel in sorted(linked):
        if (ROOT / "results" / rel).is_file() and not rel.endswith(".md"):
            files.append(
                File(f"results/{rel}", str(ROOT), config["site_dir"], config["use_directory_urls"])
            )
    return files


def on_page_markdown(markdown: str, page, config, files) -> str:
    """``../results/X`` on disk is ``results/X`` in the site."""
    return markdown.replace("](../results/", "](results/")
