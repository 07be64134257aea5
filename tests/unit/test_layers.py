"""The house rules, read from the source: which package may import which, where the one
`__main__` is, how big a package may grow, and that the code speaks of the product only."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

from paths import REPO

# Lowest first: a package imports only packages to its left (and third-party code).
LAYERS = ("api", "graph", "nlu", "voice", "sim", "executor", "assistant", "ui", "cli")
MAX_SHARE = 0.20  # of all product lines, for any one package


def _modules(package: str) -> list[Path]:
    return sorted((REPO / package).rglob("*.py"))


def _imports(path: Path) -> set[str]:
    """The top-level packages of ours that a module imports, at module level or inside functions."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.add(node.module.split(".")[0])
        elif isinstance(node, ast.Import):
            found.update(alias.name.split(".")[0] for alias in node.names)
    return found & set(LAYERS)


@pytest.mark.parametrize("package", LAYERS)
def test_a_package_imports_only_the_layers_below_it(package):
    allowed = set(LAYERS[:LAYERS.index(package) + 1])
    wrong = {f"{path.relative_to(REPO)} imports {name}"
             for path in _modules(package) for name in _imports(path) - allowed}
    assert not wrong, sorted(wrong)


def test_no_package_but_cli_imports_the_cli():
    users = {str(path.relative_to(REPO)) for package in LAYERS if package != "cli"
             for path in _modules(package) if "cli" in _imports(path)}
    assert not users


def test_the_only_package_main_is_the_clis():
    mains = sorted(str(path.relative_to(REPO)) for package in LAYERS
                   for path in _modules(package) if path.name == "__main__.py")
    assert mains == ["cli/__main__.py"]


def test_executor_holds_only_the_stepper():
    names = {path.stem for path in _modules("executor")} - {"__init__"}
    assert names <= {"runner", "closed_loop", "robot", "perception", "correction", "trace",
                     "speech", "answers", "dryrun"}, names


def test_no_package_holds_more_than_a_fifth_of_the_code():
    lines = {package: sum(len(path.read_text().splitlines()) for path in _modules(package))
             for package in LAYERS}
    total = sum(lines.values())
    too_big = {package: f"{n / total:.0%}" for package, n in lines.items() if n > MAX_SHARE * total}
    assert not too_big, too_big


HISTORY = re.compile(r"\bissues? #?\d+|\(issue\b|contracts §|design card|STYLE\.md", re.IGNORECASE)


def test_code_and_docs_speak_of_the_product_not_its_history():
    places = [*(p for package in LAYERS for p in _modules(package)), *REPO.glob("docs/*.md"),
              REPO / "README.md", *(REPO / "tests").rglob("*.py"), *(REPO / "bench").glob("*.py"),
              *(REPO / "audio_fixtures").glob("*.py"), REPO / "Makefile", REPO / "pyproject.toml"]
    found = [f"{path.relative_to(REPO)}:{number}: {line.strip()[:80]}"
             for path in places if path != Path(__file__)
             for number, line in enumerate(path.read_text().splitlines(), 1) if HISTORY.search(line)]
    assert not found, found
