"""The documentation site (`mkdocs.yml`): every page of docs/ is in the navigation once,
and `mkdocs build --strict` succeeds, so every link between pages resolves."""

import pathlib
import re
import shutil
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent


def _nav_pages() -> list[str]:
    text = (ROOT / "mkdocs.yml").read_text()
    nav = text[text.index("\nnav:"):]
    return re.findall(r"^\s*- (?:[^:\n]+: )?(\S+\.md)\s*$", nav, flags=re.M)


def test_every_page_is_in_the_navigation_once():
    pages = _nav_pages()
    on_disk = sorted(p.name for p in (ROOT / "docs").glob("*.md"))
    assert sorted(pages) == on_disk
    assert len(pages) == len(set(pages))


def _build(config, site):
    return subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict",
                           "-f", str(config), "-d", str(site)], capture_output=True, text=True)


def test_the_site_builds_strictly(tmp_path):
    run = _build(ROOT / "mkdocs.yml", tmp_path / "site")
    assert run.returncode == 0, run.stdout + run.stderr
    assert (tmp_path / "site" / "index.html").exists()
    assert 'href="../changelog/' in (tmp_path / "site" / "benchmarks" / "index.html").read_text()


def test_a_broken_link_fails_the_build(tmp_path):
    # the same configuration over a copy of docs/ whose home page links to a missing page
    docs = tmp_path / "docs"
    shutil.copytree(ROOT / "docs", docs)
    (docs / "index.md").write_text((docs / "index.md").read_text() + "\nSee [nothing](missing.md).\n")
    config = tmp_path / "mkdocs.yml"
    config.write_text((ROOT / "mkdocs.yml").read_text().replace("docs_dir: docs", f"docs_dir: {docs}"))
    run = _build(config, tmp_path / "site")
    assert run.returncode != 0
    assert "missing.md" in run.stdout + run.stderr
