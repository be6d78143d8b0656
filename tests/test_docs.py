"""The docs site keeps up with the code: every module of the package has its section on the API
page (mkdocstrings renders only the modules it is told about, so a new one would be left out
without a word), and every page the README's docs map links to exists. The strict build itself
(``mkdocs build --strict``: broken links and anchors fail) runs in CI."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def package_modules() -> set[str]:
    names = set()
    for path in (ROOT / "absmask_rl").rglob("*.py"):
        parts = path.relative_to(ROOT).with_suffix("").parts
        if parts[-1] == "__init__":
            continue
        names.add(".".join(parts))
    return names


def test_every_module_is_on_the_api_page() -> None:
    listed = set(re.findall(r"^::: (absmask_rl[\w.]*)", (ROOT / "docs" / "api.md").read_text(), re.M))
    missing = sorted(package_modules() - listed)
    assert not missing, f"docs/api.md lacks '::: <module>' lines for {missing}"
    gone = sorted(m for m in listed - package_modules() if not (ROOT / Path(*m.split("."))).is_dir())
    assert not gone, f"docs/api.md lists modules that no longer exist: {gone}"


def test_the_readme_links_only_to_pages_that_exist() -> None:
    links = re.findall(r"\]\(((?:docs/)?[\w/.-]+\.md)(?:#[\w-]+)?\)", (ROOT / "README.md").read_text())
    assert links, "the README links to no docs page"
    missing = sorted({link for link in links if not (ROOT / link).exists()})
    assert not missing, f"README.md links to missing pages: {missing}"


POINTER = re.compile(r"\b(README|docs)(?:'s)?[ ,(]*\"([^\"]+)\"")


def headings(text: str) -> set[str]:
    return {m.strip() for m in re.findall(r"^#{1,6} (.+)$", text, re.M)}


def test_every_section_a_comment_or_docstring_names_exists() -> None:
    """``README, "X"`` / ``docs "X"`` in ``conf/``, the code and the docs: X is a heading of the
    README, or of a docs page (or a page's title in the site's nav)."""
    readme = headings((ROOT / "README.md").read_text())
    site = set().union(*(headings(p.read_text()) for p in (ROOT / "docs").glob("*.md")))
    site |= set(re.findall(r"^\s+- ([^:]+): \S+\.md$", (ROOT / "mkdocs.yml").read_text(), re.M))
    files = [
        *(ROOT / "conf").rglob("*.yaml"),
        *(ROOT / "absmask_rl").rglob("*.py"),
        *(ROOT / "bench").glob("*.py"),
        *(ROOT / "docs").glob("*.md"),
        *(ROOT / name for name in ("run.py", "evaluate.py", "report.py", "study.py", "CONTRIBUTING.md")),
    ]
    stale = []
    for path in files:
        text = re.sub(r"\n\s*(?:#\s*)?", " ", path.read_text())  # a pointer may wrap a line
        for where, section in POINTER.findall(text):
            known = readme if where == "README" else site
            if section not in known:
                stale.append(f'{path.relative_to(ROOT)}: {where} "{section}"')
    assert not stale, f"pointers to sections that do not exist: {stale}"


def test_the_loggers_the_configuration_page_lists_are_the_presets() -> None:
    text = (ROOT / "docs" / "configuration.md").read_text()
    (listed,) = re.findall(r"`logger/` \(([^)]*)\)", text)
    names = sorted(n.removesuffix(" default") for n in re.findall(r"`([a-z]+)`(?: default)?", listed))
    assert names == sorted(p.stem for p in (ROOT / "conf" / "logger").glob("*.yaml"))


def test_every_timing_names_where_it_was_measured_or_links_there() -> None:
    """A time the docs quote for a tier, the quickstart or a command is measured in one place
    (docs/testing.md, docs/quickstart.md), which names the CPU; elsewhere it links there."""
    quoting = [
        "README.md",
        "docs/index.md",
        ".ci/run",
        "conf/hydra/help/absmask.yaml",
        "conf/experiment/quickstart.yaml",
    ]
    for page in (ROOT / name for name in quoting):
        quoted = re.findall(r"(?:about|~|at most)\s*\d+\s*min", page.read_text())
        assert not quoted, f"{page.relative_to(ROOT)} quotes {quoted}: link to docs/testing.md instead"
    for page in ("testing.md", "quickstart.md"):
        assert re.search(r"AMD EPYC|Intel Xeon", (ROOT / "docs" / page).read_text()), page
