"""The package's size as issue 48 counts it: code lines (non-blank lines that are neither comments
nor docstrings) and modules (``__init__.py`` included), per module with ``-v``.

    python scripts/code_size.py [absmask_rl] [-v]
"""

from __future__ import annotations

import ast
import io
import sys
import tokenize
from pathlib import Path

SKIPPED = {
    tokenize.COMMENT,
    tokenize.NL,
    tokenize.NEWLINE,
    tokenize.INDENT,
    tokenize.DEDENT,
    tokenize.ENCODING,
    tokenize.ENDMARKER,
}


def code_lines(path: Path) -> int:
    """The lines of ``path`` that hold a token of code (a docstring is not code)."""
    source = path.read_text()
    docstrings: set[int] = set()
    for node in ast.walk(ast.parse(source)):
        body = getattr(node, "body", None)
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and body:
            first = body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                if isinstance(first.value.value, str):
                    docstrings.update(range(first.lineno, first.end_lineno + 1))
    lines: set[int] = set()
    for token in tokenize.generate_tokens(io.StringIO(source).readline):
        if token.type not in SKIPPED:
            lines.update(n for n in range(token.start[0], token.end[0] + 1) if n not in docstrings)
    return len(lines)


def main(argv: list[str]) -> None:
    root = Path(next((a for a in argv if not a.startswith("-")), "absmask_rl"))
    sizes = {path: code_lines(path) for path in sorted(root.rglob("*.py"))}
    if "-v" in argv:
        for path, n in sorted(sizes.items(), key=lambda item: item[1]):
            print(f"{n:6d} {path}")
    print(f"{len(sizes)} modules, {sum(sizes.values())} code lines")


if __name__ == "__main__":
    main(sys.argv[1:])
