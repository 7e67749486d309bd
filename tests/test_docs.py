"""The documentation against the tree: every relative link of the Markdown pages reaches a file (and
its heading), every test path the code and the pages cite exists (and the test it names), the
layout page lists every module of the packages and nothing that is not there, and every `make`
target the pages name is in the Makefile. The README stays a front door (issue 21)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("climb_env", "agents", "evaluation", "train")
#: The pages: the front door, the history, docs/ and the shipped policies' READMEs.
PAGES = sorted([ROOT / "README.md", ROOT / "CHANGELOG.md", *(ROOT / "docs").rglob("*.md"),
                *(ROOT / "evaluation" / "policies").glob("*/README.md")])
#: Where code cites tests (docstrings, comments).
CODE = sorted(p for d in (*PACKAGES, "benchmarks", "scripts", "tests") for p in (ROOT / d).rglob("*.py"))
README_MAX_LINES = 250

LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$")
FENCE = re.compile(r"^\s*(```|~~~)")
TEST_PATH = re.compile(r"\btests/[\w/]+\.py(?:::\w+)?")
MAKE = re.compile(r"`make ([\w-]+)")
TARGET = re.compile(r"^([\w-]+)\s*:(?!=)", re.M)
#: A commit's short hash: 7-12 hex digits with at least one letter and one digit.
HASH = re.compile(r"\b(?=[0-9a-f]*[a-f])(?=[0-9a-f]*[0-9])[0-9a-f]{7,12}\b")


def _prose(path: Path) -> list[str]:
    """The page's lines outside fenced code blocks."""
    lines, fenced = [], False
    for line in path.read_text().splitlines():
        if FENCE.match(line):
            fenced = not fenced
        elif not fenced:
            lines.append(line)
    return lines


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped (not - or _), spaces to -."""
    text = re.sub(r"[`*]|\[([^\]]*)\]\([^)]*\)", r"\1", heading).strip().lower()
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def anchors(path: Path) -> set[str]:
    """The anchors of a page's headings, repeated ones numbered as GitHub does (-1, -2, ...)."""
    seen: dict[str, int] = {}
    out = set()
    for line in _prose(path):
        m = HEADING.match(line)
        if m:
            base = slug(m.group(2))
            n = seen.get(base, 0)
            out.add(base if n == 0 else f"{base}-{n}")
            seen[base] = n + 1
    return out


def test_slug_follows_github() -> None:
    assert slug("The safety filter's cost") == "the-safety-filters-cost"
    assert slug("Old rules: no filter, rock only") == "old-rules-no-filter-rock-only"
    assert slug("`climb_env/`: the environment") == "climb_env-the-environment"
    assert slug("baseline-plus: the paper's open problems solved") == "baseline-plus-the-papers-open-problems-solved"


def _links(page: Path) -> list[tuple[int, str]]:
    return [(k, m.group(1)) for k, line in enumerate(_prose(page), 1) for m in LINK.finditer(line)]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_reach_a_file_and_heading(page: Path) -> None:
    broken = []
    for k, target in _links(page):
        if re.match(r"[a-z]+:", target):  # http:, https:, mailto:
            continue
        file_part, _, anchor = target.partition("#")
        dest = (page.parent / file_part).resolve() if file_part else page
        if not dest.exists():
            broken.append(f"{target} (no such file)")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            broken.append(f"{target} (no heading #{anchor} in {dest.relative_to(ROOT)})")
    assert not broken, f"{page.relative_to(ROOT)}: broken links: {broken}"


def _cited_tests() -> list[tuple[Path, str]]:
    return [(path, m.group(0)) for path in [*CODE, *PAGES] for m in TEST_PATH.finditer(path.read_text())]


def test_cited_test_paths_exist() -> None:
    cited = _cited_tests()
    assert cited, "no test path cited anywhere: the pattern is wrong"
    missing = []
    for path, ref in cited:
        file_part, _, name = ref.partition("::")
        target = ROOT / file_part
        if not target.exists():
            missing.append(f"{path.relative_to(ROOT)}: {ref} (no such file)")
        elif name and not re.search(rf"^\s*(?:async\s+)?(?:def|class)\s+{name}\b", target.read_text(), re.M):
            missing.append(f"{path.relative_to(ROOT)}: {ref} (no test {name})")
    assert not missing, "stale test paths:\n" + "\n".join(missing)


def _layout_paths() -> list[str]:
    text = (ROOT / "docs" / "layout.md").read_text()
    return [p for p in re.findall(r"^\| `([^`]+)` \|", text, re.M)]


def test_layout_names_only_what_exists() -> None:
    paths = _layout_paths()
    assert len(paths) > 20, "docs/layout.md lists no paths in its tables"
    missing = [p for p in paths if not any(ROOT.glob(p.rstrip("/")))]
    assert not missing, f"docs/layout.md names paths that do not exist: {missing}"


def test_layout_lists_every_module() -> None:
    listed = [p for p in _layout_paths() if p.endswith(".py")]
    # A package's __init__ is the package itself, which its folder's heading names.
    modules = sorted(str(p.relative_to(ROOT)) for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")
                     if p.name != "__init__.py")
    unlisted = [m for m in modules if not any(Path(m).match(p) or m == p for p in listed)]
    assert not unlisted, f"modules missing from docs/layout.md: {unlisted}"


def test_make_targets_named_in_the_pages_exist() -> None:
    targets = set(TARGET.findall((ROOT / "Makefile").read_text()))
    assert {"demo", "test"} <= targets
    named = {(page.relative_to(ROOT), t) for page in PAGES for t in MAKE.findall(page.read_text())}
    unknown = sorted(str(x) for x in named if x[1] not in targets)
    assert not unknown, f"`make` targets that the Makefile lacks: {unknown}"


def test_readme_is_a_front_door() -> None:
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= README_MAX_LINES
    assert "make demo" in readme and "make test" in readme
    assert not re.search(r"\bsessions?\b", readme, re.I), "the README's history belongs in CHANGELOG.md"
    hashes = HASH.findall(readme)
    assert not hashes, f"commit hashes in the README (they belong in CHANGELOG.md): {hashes}"


def test_the_readme_says_what_make_demo_runs() -> None:
    readme = re.sub(r"\s+", " ", (ROOT / "README.md").read_text())
    said = re.search(r"`make demo` runs `([^`]+)`", readme)
    assert said, "the README no longer says what `make demo` runs"
    recipe = re.search(r"^demo:.*\n((?:\t.*\n)+)", (ROOT / "Makefile").read_text(), re.M)
    assert recipe, "the Makefile has no demo recipe"
    command = re.sub(r"\S*/bin/", "", recipe.group(1)).strip()
    assert said.group(1) in command, f"README: {said.group(1)!r}; Makefile: {command!r}"
