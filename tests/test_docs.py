"""The documentation: a README a newcomer finishes, and links in it and in docs/ that work.

Checks README.md's length, that every relative Markdown link (and image) in README.md,
tests/README.md and docs/*.md names a file that exists and, with ``#anchor``, a heading of
that file (GitHub's slugs), and that every page in docs/ is reachable from the README.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
README_MAX_LINES = 200

FENCE = re.compile(r"^\s*(```|~~~)")
INLINE_CODE = re.compile(r"`[^`\n]*`")
# [text](target) and ![alt](target); the target up to whitespace or ")", an optional title.
LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$")
SCHEME = re.compile(r"^[a-zA-Z][a-zA-Z0-9+.-]*:")


def prose_lines(text: str) -> list[tuple[int, str]]:
    """(line number, line) outside fenced code blocks, with inline code removed."""
    out: list[tuple[int, str]] = []
    fenced = False
    for n, line in enumerate(text.splitlines(), 1):
        if FENCE.match(line):
            fenced = not fenced
            continue
        if not fenced:
            out.append((n, INLINE_CODE.sub("", line)))
    return out


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: rendered text, lower case, punctuation dropped,
    spaces to hyphens."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # links: their text
    text = text.replace("`", "").replace("*", "")
    text = re.sub(r"<[^>]+>", "", text).strip().lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(path: Path) -> set[str]:
    """Every heading's anchor in a Markdown file, repeats numbered as GitHub does."""
    seen: dict[str, int] = {}
    out: set[str] = set()
    fenced = False
    for line in path.read_text().splitlines():
        if FENCE.match(line):
            fenced = not fenced
            continue
        m = None if fenced else HEADING.match(line)
        if m is None:
            continue
        base = slug(m.group(2))
        k = seen.get(base, 0)
        seen[base] = k + 1
        out.add(base if k == 0 else f"{base}-{k}")
    return out


def links(path: Path) -> list[tuple[int, str]]:
    return [
        (n, m.group(1)) for n, line in prose_lines(path.read_text()) for m in LINK.finditer(line)
    ]


def broken_links(path: Path) -> list[str]:
    """Each relative link of a Markdown file whose file or heading does not exist."""
    bad: list[str] = []
    for n, target in links(path):
        if SCHEME.match(target):
            continue  # http:, https:, mailto:
        where = f"{path.name}:{n}: {target}"
        if target.startswith("/"):
            bad.append(f"{where} (absolute path)")
            continue
        file_part, _, anchor = target.partition("#")
        dest = (path.parent / file_part).resolve() if file_part else path
        if not dest.exists():
            bad.append(f"{where} (no such file)")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            bad.append(f"{where} (no heading #{anchor} in {dest.name})")
    return bad


def markdown_files() -> list[Path]:
    return [REPO / "README.md", REPO / "tests" / "README.md", *sorted((REPO / "docs").glob("*.md"))]


def test_readme_is_short() -> None:
    n = len((REPO / "README.md").read_text().splitlines())
    assert n < README_MAX_LINES, f"README.md has {n} lines; move detail into docs/"


@pytest.mark.parametrize("path", markdown_files(), ids=lambda p: str(p.relative_to(REPO)))
def test_relative_links_resolve(path: Path) -> None:
    assert path.exists()
    bad = broken_links(path)
    assert not bad, "\n".join(bad)


def test_every_doc_is_reachable_from_the_readme() -> None:
    """Each docs/*.md is linked from the README or from a page the README links to."""
    todo, seen = [REPO / "README.md"], set()
    while todo:
        page = todo.pop()
        if page in seen or not page.exists() or page.suffix != ".md":
            continue
        seen.add(page)
        for _, target in links(page):
            file_part = target.partition("#")[0]
            if file_part and not SCHEME.match(target):
                todo.append((page.parent / file_part).resolve())
    docs = {p.resolve() for p in (REPO / "docs").glob("*.md")}
    assert sorted(p.name for p in docs - seen) == []


def test_checker_finds_broken_links(tmp_path: Path) -> None:
    """The checker itself: a missing file, a missing heading and an absolute path are found;
    fenced code, inline code, URLs and good anchors are not."""
    (tmp_path / "other.md").write_text("# Other page\n\n## The `field` scenario: results\n")
    page = tmp_path / "page.md"
    page.write_text(
        "# Title\n\n## Title\n\n"
        "[ok](other.md) [ok](other.md#the-field-scenario-results) [ok](#title-1)\n"
        "[ok](https://example.org/x.md) `[code](nowhere.md)`\n"
        "```\n[fenced](nowhere.md)\n# not a heading\n```\n"
        "[bad](missing.md) [bad](other.md#no-such-heading) [bad](#not-a-heading)\n"
        "![bad](/abs/figure.png)\n"
    )
    bad = broken_links(page)
    assert [b.split(": ", 1)[1].split(" ")[0] for b in bad] == [
        "missing.md",
        "other.md#no-such-heading",
        "#not-a-heading",
        "/abs/figure.png",
    ]


@pytest.mark.parametrize(
    ("heading", "anchor"),
    [
        (
            "Where FeedNav differs from DESIGN.md, and what is written by hand",
            "where-feednav-differs-from-designmd-and-what-is-written-by-hand",
        ),
        ("Operator page and `feednav status`", "operator-page-and-feednav-status"),
        (
            "The cabin's GNSS error model: Gauss–Markov states per antenna",
            "the-cabins-gnss-error-model-gaussmarkov-states-per-antenna",
        ),
        (
            "Stewart manipulator (TS/SINS, atmosphere, kinematic fallback)",
            "stewart-manipulator-tssins-atmosphere-kinematic-fallback",
        ),
    ],
)
def test_slug_is_githubs(heading: str, anchor: str) -> None:
    assert slug(heading) == anchor
