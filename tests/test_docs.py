"""Citations of Markdown files point at files that exist, and cited
sections at headings that exist (docs/README.md, "Citing these pages").

What is scanned: the comments and string literals (docstrings included) of
every Python file under ``uam_drake/``, ``analysis/`` and ``tests/``
(adjacent string literals and consecutive comment lines are joined first,
so a citation may wrap); the whole text of ``README.md``, ``docs/*.md``,
the Markdown under ``analysis/results/``, the shipped scenarios
(``uam_drake/scenarios/*.yaml``) and the model files (``models/*.urdf``,
``models/*.sdf``).

The rule that tells a reference to a repository file from the name of a
file a program writes (such as the ``report.md`` that ``uam-drake analyze``
writes into its ``--out`` folder):

1. A name with a ``/`` is a repository path, relative to the repository
   root (``docs/equations.md``, ``analysis/results/stability/report.md``;
   ``*`` is a glob that must match at least one file), unless its first
   component is ``out`` (the CLI's default output folder) or an upper-case
   placeholder such as ``DIR``: those are outputs. A name that starts
   with ``../`` or ``./`` (a link from ``docs/`` to
   ``../analysis/results/…``) is relative to the file that holds it, and
   must stay inside the repository.
2. A bare name in upper case (``README.md``, ``CHANGELOG.md``, …: the
   convention for top-level project documents) is a repository file at
   the root. A bare lower-case name (``report.md``, ``table.md``) is the
   name of an output file and is not checked.
3. In Markdown files, link targets ``[text](target.md#anchor)`` are also
   resolved relative to the file that holds them, and an anchor must be
   the GitHub slug of a heading of the target.

Sections: a ``§N`` (or ``§N.M``) that follows a ``docs/*.md`` name (several
may follow: ``docs/equations.md §1.1, §1.4``) must be a heading
``## §N …`` of that page. A ``§N`` anywhere else in a docs page refers to
that page; in any other file it must follow the page it belongs to.
Finally the tests a docs page names as ``tests/<file>.py::<test>`` must
exist, and the example ``hardware:`` section of docs/hardware.md §5 must
load.
"""

import glob
import io
import re
import tokenize
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


PYTHON_SOURCES = ("uam_drake/**/*.py", "analysis/**/*.py", "tests/**/*.py")
TEXT_SOURCES = ("README.md", "docs/*.md", "analysis/results/**/*.md",
                "uam_drake/scenarios/*.yaml", "models/*.urdf",
                "models/*.sdf")
OUTPUT_FOLDERS = {"out"}

# A Markdown file name, possibly with a folder path; never the tail of a
# longer path or of a URL (the look-behind refuses a preceding "/").
MD_NAME = re.compile(r"(?<![\w./*-])((?:[\w.*-]+/)*[\w*-][\w.*-]*\.md)"
                     r"(?![\w-])")
ROOT_DOCUMENT = re.compile(r"[A-Z][A-Z0-9_-]*\.md")
SECTION = r"§\s?\d+(?:\.\d+)*"
CITATION = re.compile(r"((?:[\w.-]+/)*[\w.-]+\.md)`?((?:\s*(?:,|and|–|to)?"
                      r"\s*`?" + SECTION + r"`?)+)")
SECTION_NUMBER = re.compile(r"§\s?(\d+(?:\.\d+)*)")
HEADING = re.compile(r"^#{1,6}\s+§(\d+(?:\.\d+)*)\b", re.MULTILINE)
LINK = re.compile(r"\]\(([^)\s]+?\.md)(#[^)\s]*)?\)")
NAMED_TEST = re.compile(r"(tests/[\w/]+\.py)::(\w+)")
FSTRING_MIDDLE = getattr(tokenize, "FSTRING_MIDDLE", None)
FSTRING_PARTS = {getattr(tokenize, name) for name in (
    "FSTRING_START", "FSTRING_MIDDLE", "FSTRING_END")
    if hasattr(tokenize, name)}


# ----------------------------------------------------------------------------
# Extraction.

def _string_body(token: str) -> str:
    """The text of a string literal token, prefix and quotes removed."""
    body = token.lstrip("rRbBuUfF")
    for quote in ('"""', "'''", '"', "'"):
        if body.startswith(quote) and body.endswith(quote) and \
                len(body) >= 2 * len(quote):
            return body[len(quote):-len(quote)]
    return body


def python_texts(source: str):
    """(line, text) of every comment block and string literal of a Python
    source; adjacent literals and consecutive comment lines joined."""
    texts = []
    current = None          # [kind, line, parts, last line]
    for token in tokenize.generate_tokens(io.StringIO(source).readline):
        kind = token.type
        if kind == tokenize.STRING or kind in FSTRING_PARTS:
            # Python ≥ 3.12 splits an f-string into START, MIDDLE, END.
            text = (_string_body(token.string) if kind == tokenize.STRING
                    else token.string if kind == FSTRING_MIDDLE else "")
            if current and current[0] == "string":
                current[2].append(text)
            else:
                current = ["string", token.start[0], [text], token.end[0]]
                texts.append(current)
            current[3] = token.end[0]
        elif kind == tokenize.COMMENT:
            text = token.string.lstrip("#").strip()
            if (current and current[0] == "comment"
                    and token.start[0] == current[3] + 1):
                current[2].append(text)
            else:
                current = ["comment", token.start[0], [text], token.end[0]]
                texts.append(current)
            current[3] = token.end[0]
        elif kind in (tokenize.NL, tokenize.INDENT, tokenize.DEDENT):
            continue        # keeps adjacent literals / comment lines joined
        else:
            current = None
    return [(line, " ".join(parts) if kind == "comment" else "".join(parts))
            for kind, line, parts, _ in texts]


def matching(pattern: str, root: Path = REPO) -> list:
    """The files of a glob, sorted; a glob that finds nothing is an error
    (a moved folder must not leave its check silently empty)."""
    paths = sorted(root.glob(pattern))
    if not paths:
        raise AssertionError(f"the glob {pattern!r} matches no file under "
                             f"{root}")
    return paths


def sources():
    """(path relative to the repository, [(line, text)], is_markdown). This
    file is left out: its samples of broken citations are broken on
    purpose."""
    found = {}
    for pattern in PYTHON_SOURCES:
        for path in matching(pattern):
            if ".venv" in path.parts or path == Path(__file__).resolve():
                continue
            found[path] = (python_texts(path.read_text()), False)
    for pattern in TEXT_SOURCES:
        for path in matching(pattern):
            found[path] = ([(1, path.read_text())], path.suffix == ".md")
    return [(path.relative_to(REPO).as_posix(), texts, markdown)
            for path, (texts, markdown) in found.items()]


def classify(name: str) -> str:
    """"repository" (must exist) or "output" (a file a program writes)."""
    if "/" in name:
        first = name.split("/")[0]
        if first in OUTPUT_FOLDERS or re.fullmatch(r"[A-Z][A-Z_]*", first):
            return "output"
        return "repository"
    return "repository" if ROOT_DOCUMENT.fullmatch(name) else "output"


def exists(name: str, where: str = ".") -> bool:
    """Whether the repository path ``name`` names a file; ``where`` is the
    repository-relative file that cites it (for ``../`` and ``./``)."""
    base = REPO
    if name.startswith(("../", "./")):
        base = (REPO / where).parent
        if not (base / name).resolve().is_relative_to(REPO):
            return False
    if "*" in name:
        return bool(glob.glob(str(base / name), recursive=True))
    return (base / name).is_file()


def headings(path: Path) -> set:
    return set(HEADING.findall(path.read_text()))


def github_slug(heading: str, seen: dict) -> str:
    slug = re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")
    count = seen.get(slug, 0)
    seen[slug] = count + 1
    return slug if count == 0 else f"{slug}-{count}"


def anchors(path: Path) -> set:
    seen = {}
    return {github_slug(h, seen) for h in re.findall(
        r"^#{1,6}\s+(.*?)\s*#*\s*$", path.read_text(), re.MULTILINE)}


def _line_of(text: str, start_line: int, index: int) -> int:
    return start_line + text.count("\n", 0, index)


def problems_in(where: str, texts, markdown: bool) -> list:
    """Every broken citation in the (line, text) pieces of file ``where``
    (repository-relative), as "file:line: what"."""
    problems = []
    own_sections = (headings(REPO / where)
                    if markdown and where.startswith("docs/") else None)
    for start, text in texts:
        for match in MD_NAME.finditer(text):
            name = match.group(1)
            if classify(name) == "repository" and not exists(name, where):
                line = _line_of(text, start, match.start())
                problems.append(f"{where}:{line}: '{name}' does not exist "
                                "in the repository")
        attached = []
        for match in CITATION.finditer(text):
            attached.append(match.span(2))
            name = match.group(1)
            line = _line_of(text, start, match.start())
            numbers = SECTION_NUMBER.findall(match.group(2))
            if not (name.startswith("docs/") and (REPO / name).is_file()):
                problems.append(f"{where}:{line}: § cited for '{name}', "
                                "which is not a docs/ page")
                continue
            available = headings(REPO / name)
            for number in numbers:
                if number not in available:
                    problems.append(f"{where}:{line}: {name} has no "
                                    f"section §{number}")
        for match in SECTION_NUMBER.finditer(text):
            if any(a <= match.start() < b for a, b in attached):
                continue
            line = _line_of(text, start, match.start())
            if own_sections is not None:
                if match.group(1) not in own_sections:
                    problems.append(f"{where}:{line}: this page has no "
                                    f"section §{match.group(1)}")
            else:
                problems.append(f"{where}:{line}: §{match.group(1)} without "
                                "the docs/ page it belongs to")
        if markdown:
            for match in LINK.finditer(text):
                target, anchor = match.group(1), match.group(2)
                if "://" in target:
                    continue
                path = (REPO / where).parent / target
                line = _line_of(text, start, match.start())
                if not path.is_file():
                    problems.append(f"{where}:{line}: link to missing "
                                    f"'{target}'")
                elif anchor and anchor[1:] not in anchors(path):
                    problems.append(f"{where}:{line}: '{target}' has no "
                                    f"heading for '{anchor}'")
    return problems


# ----------------------------------------------------------------------------
# The rule itself (so that it can fail).

NOTES = "MATH" + "." + "md"        # a notes file that is not in the repo


def _check(text, where="uam_drake/example.py"):
    return problems_in(where, [(1, text)], markdown=False)


def test_the_rule_flags_missing_files_and_sections():
    assert _check(f"see {NOTES} §3")                  # bare upper-case name
    assert _check(f"(the project's notes, `{NOTES}`)")
    assert _check("docs/equations.md §99")            # no such section
    assert _check("docs/nowhere.md")                  # no such page
    assert _check("analysis/results/*/nothing.md")    # glob without a match
    assert _check("γ(d) of Eq. 19 (§4.4)")            # orphan section
    assert not _check("docs/equations.md §4.4, §7.2 and `§8`")
    assert not _check("analysis/results/*/report.md, README.md")
    # Names of files the programs write, and URLs, are not references.
    assert not _check("writes report.md and table.md to out/fig2/report.md"
                      " and DIR/report.md")
    assert not _check("https://example.com/docs/missing.md")


def test_names_relative_to_the_citing_file():
    """A docs page reaches the results as ``../analysis/results/…``."""
    def check(text):
        return problems_in("docs/README.md", [(1, text)], markdown=True)
    assert not check("[report](../analysis/results/fig3/report.md)")
    assert not check("see ../analysis/results/*/report.md and ./design.md")
    assert check("[report](../analysis/results/fig3/nothing.md)")
    assert check("../docs/nowhere.md")
    assert check("../../outside.md")                 # leaves the repository
    assert _check("../design.md", where="docs/README.md")   # not docs/../


def test_python_texts_join_wrapped_citations():
    source = ('x = ("a wrapped citation: docs/equations.md "\n'
              '     "§7.1")\n'
              '# a comment: docs/equations.md\n'
              '# §7.2 continues here\n')
    texts = dict(python_texts(source))
    assert texts[1] == "a wrapped citation: docs/equations.md §7.1"
    assert texts[3] == "a comment: docs/equations.md §7.2 continues here"
    assert not problems_in("uam_drake/example.py", list(texts.items()),
                           False)


# ----------------------------------------------------------------------------
# The repository.

SOURCES = sources()


def test_the_scan_sees_the_citations():
    """Guards against a rule that silently matches nothing."""
    cited = sum(len(CITATION.findall(text)) for where, texts, _ in SOURCES
                if where.startswith("uam_drake/") for _, text in texts)
    assert cited >= 30
    scanned = {where for where, _, _ in SOURCES}
    assert {"README.md", "docs/equations.md", "docs/design.md",
            "docs/hardware.md", "docs/README.md", "uam_drake/cli.py",
            "analysis/paper_uam_experiments.py", "models/uam.urdf",
            "analysis/results/stability/report.md"} <= scanned


@pytest.mark.parametrize("where, texts, markdown", SOURCES,
                         ids=[s[0] for s in SOURCES])
def test_cited_markdown_files_and_sections_exist(where, texts, markdown):
    problems = problems_in(where, texts, markdown)
    assert not problems, "\n".join(problems)


def test_docs_sections_are_unique():
    for path in matching("docs/*.md"):
        numbers = HEADING.findall(path.read_text())
        assert len(numbers) == len(set(numbers)), path.name


def test_tests_named_in_the_docs_exist():
    named = 0
    for path in [REPO / "README.md"] + matching("docs/*.md"):
        for file, name in NAMED_TEST.findall(path.read_text()):
            named += 1
            assert (REPO / file).is_file(), f"{path.name}: {file}"
            assert re.search(rf"^def {name}\(", (REPO / file).read_text(),
                             re.MULTILINE), f"{path.name}: {file}::{name}"
    assert named >= 100


def test_every_source_glob_matches_a_file():
    for pattern in PYTHON_SOURCES + TEXT_SOURCES + ("docs/*.md",):
        assert matching(pattern), pattern
    with pytest.raises(AssertionError, match="matches no file"):
        matching("docs/*.nothing")


def test_the_hardware_example_loads():
    """The ``hardware:`` example of docs/hardware.md §5, appended to the
    shipped default scenario, loads and is deployable."""
    from uam_drake.deploy.deploy import CheckDeployScenario
    from uam_drake.scenario import LoadScenario, ScenarioDirectory

    text = (REPO / "docs/hardware.md").read_text()
    section = text[text.index("## §5"):text.index("## §6")]
    (example,) = re.findall(r"```yaml\n(.*?)```", section, re.DOTALL)
    scenario = LoadScenario(text=(ScenarioDirectory() / "default.yaml")
                            .read_text() + "\n" + example)
    CheckDeployScenario(scenario)
    assert scenario.hardware.mavlink.connection == "/dev/ttyAMA0,921600"
    assert scenario.hardware.mavlink.local_frame.translation[2] == 0.21
