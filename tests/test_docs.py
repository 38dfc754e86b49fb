"""References into docs/ resolve: every ``docs/<file>.md#<anchor>`` (and bare ``docs/<file>.md``)
written in balancebot/, tests/ and README.md names an existing file and, with an anchor, one of
its headings (anchors computed as GitHub does); links between the documents resolve too; and
no reference to the design notes that lived outside the repository remains."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
THIS = Path(__file__).resolve()

#: ``docs/method.md#admittance`` or ``docs/method.md``; the anchor stops at what cannot be in one
DOC_REF = re.compile(r"docs/([A-Za-z0-9_.-]+?\.md)(?:#([A-Za-z0-9_\-]+))?")
#: a relative Markdown link from one document to another: ``](method.md#admittance)``
DOC_LINK = re.compile(r"\]\(([A-Za-z0-9_.-]+\.md)(?:#([^)\s]*))?\)")
#: references to the old design notes (a bare ``protocols.md`` is one unless ``docs/`` precedes it)
OLD_REFERENCES = (
    re.compile(r"DESIGN ?§"),
    re.compile(r"DESIGN\.md"),
    re.compile(r"control_sim"),
    re.compile(r"sim_lessons"),
    re.compile(r"anchors\.md"),
)
#: outside docs/ (inside, documents link to each other relatively)
BARE_PROTOCOLS = re.compile(r"(?<!docs/)\bprotocols\.md")
FENCE = re.compile(r"^\s*(```|~~~)")
HEADING = re.compile(r"^ {0,3}(#{1,6})\s+(.*?)\s*#*\s*$")


def github_anchor(heading: str) -> str:
    """The anchor GitHub gives a heading: inline markup dropped, lowercase, every character but
    letters, digits, '_', '-' and spaces dropped, spaces turned into '-'."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # links and images: their text
    text = re.sub(r"<[^>]+>", "", text)  # inline HTML
    text = text.replace("`", "").replace("*", "")
    text = text.strip().lower()
    text = "".join(c for c in text if c.isalnum() or c in "_- ")
    return text.replace(" ", "-")


def anchors(markdown: str) -> set[str]:
    """Every heading's anchor in a Markdown text (fenced code skipped), with GitHub's ``-1``,
    ``-2`` … suffixes for repeated headings."""
    seen: dict[str, int] = {}
    found: set[str] = set()
    fenced = False
    for line in markdown.splitlines():
        if FENCE.match(line):
            fenced = not fenced
            continue
        match = None if fenced else HEADING.match(line)
        if match is None:
            continue
        base = github_anchor(match.group(2))
        n = seen.get(base, 0)
        seen[base] = n + 1
        found.add(base if n == 0 else f"{base}-{n}")
    return found


def _sources() -> list[Path]:
    files = sorted((ROOT / "balancebot").rglob("*.py")) + sorted((ROOT / "tests").rglob("*.py"))
    return [*files, ROOT / "README.md"]


def _references() -> list[tuple[str, int, str, str | None]]:
    """(where, line, document, anchor) of every docs/ reference in the code, tests and README."""
    refs = []
    for path in _sources():
        if path.resolve() == THIS:
            continue
        text = path.read_text(encoding="utf-8")
        for number, line in enumerate(text.splitlines(), 1):
            for match in DOC_REF.finditer(line):
                refs.append((str(path.relative_to(ROOT)), number, match[1], match[2]))
    return refs


def _check(where: str, document: str, anchor: str | None) -> str:
    """Empty when ``docs/<document>#<anchor>`` resolves, else what is wrong."""
    path = DOCS / document
    if not path.is_file():
        return f"{where}: docs/{document} does not exist"
    if anchor is not None and anchor not in anchors(path.read_text(encoding="utf-8")):
        return f"{where}: docs/{document} has no heading with the anchor #{anchor}"
    return ""


def test_github_anchors() -> None:
    assert github_anchor("Whole-body IK") == "whole-body-ik"
    assert github_anchor("Xsens MVN network streamer") == "xsens-mvn-network-streamer"
    assert github_anchor("What was fitted and what is predicted") == (
        "what-was-fitted-and-what-is-predicted"
    )
    assert github_anchor("The `T_a_b` names (ours)") == "the-t_a_b-names-ours"
    assert github_anchor("Loram, Maganaris & Lakie 2007") == "loram-maganaris--lakie-2007"
    assert anchors("# A\n## A\n```\n# not a heading\n```\n### B.\n") == {"a", "a-1", "b"}


def test_the_code_refers_to_docs() -> None:
    """The code, tests and README point into docs/ (so the check below has something to do)."""
    assert len(_references()) >= 30


@pytest.mark.parametrize("document", sorted(p.name for p in DOCS.glob("*.md")))
def test_every_document_is_in_the_index(document: str) -> None:
    if document != "README.md":
        assert f"({document})" in (DOCS / "README.md").read_text(encoding="utf-8")


def test_every_docs_reference_resolves() -> None:
    problems = [
        problem
        for where, line, document, anchor in _references()
        if (problem := _check(f"{where}:{line}", document, anchor))
    ]
    assert not problems, "\n".join(problems)


def test_links_between_documents_resolve() -> None:
    problems = []
    for path in sorted(DOCS.glob("*.md")):
        text = path.read_text(encoding="utf-8")
        own = anchors(text)
        for match in DOC_LINK.finditer(text):
            problem = _check(f"docs/{path.name}", match[1], match[2] or None)
            if problem:
                problems.append(problem)
        for match in re.finditer(r"\]\(#([^)\s]+)\)", text):
            if match[1] not in own:
                problems.append(f"docs/{path.name}: no heading with the anchor #{match[1]}")
    assert not problems, "\n".join(problems)


def test_no_reference_to_the_old_design_notes() -> None:
    paths = [p for p in _sources() if p.resolve() != THIS] + sorted(DOCS.glob("*.md"))
    found = []
    for path in paths:
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            patterns = OLD_REFERENCES if path.parent == DOCS else (*OLD_REFERENCES, BARE_PROTOCOLS)
            for pattern in patterns:
                if pattern.search(line):
                    found.append(f"{path.relative_to(ROOT)}:{number}: {line.strip()}")
    assert not found, "references to documents outside the repository:\n" + "\n".join(found)


#: A module path in the prose: ``balancebot/x.py`` or a stage folder's ``control/x.py``.
MODULE_PATH = re.compile(
    r"(?<![\w/])((?:balancebot/)?(?:core|robot|drivers|balance|control|runtime|sim|analysis"
    r"|experiment|viz|cli)/[\w/]+\.py|balancebot/\w+\.py)"
)


def test_module_paths_in_the_prose_exist() -> None:
    """Every module the README and docs/ name by path is where they say (the layout moves)."""
    missing = []
    for path in [ROOT / "README.md", *sorted(DOCS.glob("*.md"))]:
        for match in MODULE_PATH.finditer(path.read_text(encoding="utf-8")):
            module = match[1] if match[1].startswith("balancebot/") else f"balancebot/{match[1]}"
            if not (ROOT / module).exists():
                missing.append(f"{path.relative_to(ROOT)}: {match[1]}")
    assert not missing, "module paths that do not exist:\n" + "\n".join(missing)
