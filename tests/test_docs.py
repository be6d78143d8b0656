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
