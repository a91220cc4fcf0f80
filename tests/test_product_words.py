"""The tree speaks of the product: no words about how the project was built.

Every file git tracks is read (text files only: a file with a NUL byte in its first 8 kB,
or one that is not UTF-8, is skipped) and searched for words that describe the making of
the project instead of the product: numbered work sessions, issue numbers, the names of
working branches, the people who built it ("team lead", "helpers"), "CI failure of …",
and citations of a design document the repository does not hold (``DESIGN.md``; the
design contract is ``docs/architecture.md``). A hit fails the test with ``file:line`` and
the text, every hit at once.

What is exempt, and why:

- **Recorded inputs stay as recorded**: a study's ``meta.json``, its records
  (``*.jsonl``, ``*.jsonl.gz``), ``trials.csv``, logs (``*.log`` and anything under a
  ``logs/`` directory), the parameter files and object specs a study ran with (``*.yaml``
  under ``docs/results/``), and, in a committed ``report.md``, the parameter YAML the
  report quotes from ``meta.json`` (its fenced ``yaml`` blocks). Editing them would make
  them disagree with what ran.
- **A pre-registration** (``PREREGISTRATION.md``) is fixed before its study's first record
  and cited by the commit that registered it; it stays as registered.
- **This file**: its patterns and the planted examples of its own tests.

Where a pattern's word is also a product word, the pattern is narrowed instead of the word
being renamed:

- ``session`` alone is pytest's fixture scope (``scope="session"``) and a POSIX process
  session (``start_new_session``): only a *numbered* session (``Session 3``, ``session-9``,
  ``sessions 14 and 15``), ``session's`` and "this/that/one/… session" are hits.
- ``#<n>`` is an issue reference only where it starts a word: after a space, a bracket or
  the line's start. A colour (``#1f77b4``) has letters after its digits, an upstream bug
  of a dependency is written ``owner/repo#n`` (a fact about that dependency: the ``#`` then
  follows a word character), and ``#SBATCH`` has no digits.
- ``helper`` (one function, e.g. "one helper destroys every action server") stays a
  product word; the plural named the people who built the tree, and a module's set of
  functions is called "functions".
- ``branch`` stays (a branch misprediction, a code branch); "this branch" and the working
  branches' own names (``s<n>-<word>``, ``h-observe``, ``h-perception``, ``h-lean``) are hits.
"""

from __future__ import annotations

import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

#: (what it is, pattern). Case-insensitive where a capital letter changes nothing.
PATTERNS: tuple[tuple[str, re.Pattern[str]], ...] = (
    ("a numbered work session", re.compile(r"\bsessions?[ -]\d+", re.IGNORECASE)),
    ("a work session", re.compile(
        r"\bsession's\b|\b(?:this|that|one|earlier|previous|next|later|same) session\b",
        re.IGNORECASE)),
    ("an issue number", re.compile(r"\bissues? ?#?\d+", re.IGNORECASE)),
    ("the issues", re.compile(r"\bissue's\b|\bthe issues\b|\bfrom the issues\b", re.IGNORECASE)),
    ("a #<n> issue reference", re.compile(r"(?<![\w/&#-])#\d+(?![\w-])")),
    ("a working-branch name", re.compile(
        r"\bs\d+-[a-z]+|\bh-(?:observe|perception|lean)\b|\bthis branch\b|\bmerg(?:ed|ing) main\b",
        re.IGNORECASE)),
    ("the team lead", re.compile(r"\bteam lead\b|\bthe lead\b|\blead's\b", re.IGNORECASE)),
    ("helpers (the people who built it)", re.compile(r"\bhelper's\b|\bhelpers\b", re.IGNORECASE)),
    ("a CI failure", re.compile(r"\bCI failure of\b", re.IGNORECASE)),
    ("a design document not in the repository", re.compile(r"\bDESIGN\.md\b")),
)

#: A line can only hit if its lower-cased text holds one of these (or ``#<digit>``, or
#: ``s<digits>-``): most files hold none, and a substring test is far cheaper than the patterns.
KEYWORDS = ("session", "issue", "lead", "helper", "ci failure", "design.md", "branch", "h-observe",
            "h-perception", "h-lean", "merg")
CANDIDATE = re.compile(r"#\d|\bs\d+-")

RECORDED_NAMES = frozenset({"meta.json", "trials.csv", "PREREGISTRATION.md"})
RECORDED_SUFFIXES = (".jsonl", ".jsonl.gz", ".log")
SELF = Path(__file__).resolve().relative_to(REPO).as_posix()


@dataclass(frozen=True)
class Hit:
    """One occurrence: ``path:line: what: text``."""

    path: str
    line: int
    what: str
    text: str

    def __str__(self) -> str:
        return f"{self.path}:{self.line}: {self.what}: {self.text.strip()[:160]}"


def is_exempt(path: str) -> bool:
    """Whether the whole file is a recorded input (or this file); ``path`` is repo-relative."""
    parts = Path(path).parts
    name = parts[-1]
    if path == SELF or name in RECORDED_NAMES or name.endswith(RECORDED_SUFFIXES):
        return True
    if "logs" in parts[:-1]:
        return True
    return path.startswith("docs/results/") and name.endswith(".yaml")


def has_candidate(text: str) -> bool:
    """Whether some pattern could match in ``text`` (a cheap test before the patterns)."""
    lower = text.lower()
    return any(keyword in lower for keyword in KEYWORDS) or CANDIDATE.search(lower) is not None


def scan_text(path: str, text: str) -> list[Hit]:
    """Every hit in ``text`` (the contents of ``path``), without the file-level exemptions.

    In a ``report.md`` the fenced ``yaml`` blocks (the parameters quoted from ``meta.json``)
    are skipped.
    """
    if not has_candidate(text):
        return []
    quoted_yaml = False
    skip_quoted = Path(path).name == "report.md"
    hits: list[Hit] = []
    for number, line in enumerate(text.splitlines(), start=1):
        fence = line.strip()
        if skip_quoted and fence.startswith("```"):
            quoted_yaml = fence == "```yaml" if not quoted_yaml else False
            continue
        if quoted_yaml or not has_candidate(line):
            continue
        for what, pattern in PATTERNS:
            if pattern.search(line):
                hits.append(Hit(path, number, what, line))
    return hits


def read_text(file: Path) -> str | None:
    """The file as text, or ``None`` for a binary file (a NUL byte early on, or not UTF-8)."""
    data = file.read_bytes()
    if b"\0" in data[:8192]:
        return None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return None


def scan_file(root: Path, path: str) -> list[Hit]:
    """The hits of one repo-relative ``path`` under ``root``, its exemptions applied."""
    if is_exempt(path):
        return []
    file = root / path
    if not file.is_file():  # deleted in the working tree, not yet in the index
        return []
    text = read_text(file)
    return [] if text is None else scan_text(path, text)


def tracked_files(root: Path) -> list[str]:
    listing = subprocess.run(["git", "ls-files", "-z"], cwd=root, check=True, capture_output=True).stdout
    return [name for name in listing.decode("utf-8").split("\0") if name]


def scan_tree(root: Path = REPO) -> list[Hit]:
    return [hit for path in tracked_files(root) for hit in scan_file(root, path)]


def test_the_tree_has_no_words_about_how_it_was_built() -> None:
    hits = scan_tree()
    assert not hits, f"{len(hits)} words about how the project was built:\n" + "\n".join(map(str, hits))


def test_a_planted_session_number_is_found_with_its_line(tmp_path: Path) -> None:
    (tmp_path / "notes.md").write_text("# Notes\n\nMeasured in Session 3, alone on the machine.\n")
    hits = scan_file(tmp_path, "notes.md")
    assert [(hit.path, hit.line, hit.what) for hit in hits] == [("notes.md", 3, "a numbered work session")]
    assert "notes.md:3: a numbered work session: Measured in Session 3" in str(hits[0])


def test_every_pattern_finds_what_it_names(tmp_path: Path) -> None:
    planted = {
        "session-9 probe": "a numbered work session",
        "at this session's code": "a work session",
        "the target of issue #13": "an issue number",
        "the issue's two counts": "the issues",
        "see #6 for the plan": "a #<n> issue reference",
        "re-drawn on branch s5-regime": "a working-branch name",
        "the lead re-runs it": "the team lead",
        "two other helpers loading the machine": "helpers (the people who built it)",
        "which was a CI failure of the suite": "a CI failure",
        "DESIGN.md §1 step 1": "a design document not in the repository",
    }
    (tmp_path / "planted.py").write_text("".join(f"# {text}\n" for text in planted))
    found: dict[int, set[str]] = {}
    for hit in scan_file(tmp_path, "planted.py"):
        found.setdefault(hit.line, set()).add(hit.what)
    for line, what in enumerate(planted.values(), start=1):
        assert what in found.get(line, set()), f"line {line} ({what}) not found: {found.get(line)}"
    assert set(planted.values()) == {what for what, _ in PATTERNS}  # every pattern is exercised


def test_product_words_and_recorded_inputs_are_not_hits(tmp_path: Path) -> None:
    product = (
        '@pytest.fixture(scope="session")\n'
        "subprocess.Popen(cmd, start_new_session=True)  # own session: the graph decides how children stop\n"
        'COLOURS = ("#1f77b4", "#ff7f0e")\n'
        "upstream: eProsima/Fast-DDS#5053\n"
        "#SBATCH --array=0-15\n"
        "a lookup, not a mask: no branch per match; one helper destroys them\n"
        "1. Set-up. 2. Sense.\n"
    )
    (tmp_path / "product.py").write_text(product)
    assert scan_file(tmp_path, "product.py") == []
    study = tmp_path / "docs" / "results" / "study"
    (study / "logs").mkdir(parents=True)
    for name in ("meta.json", "trials.csv", "records.jsonl", "logs/planner.log", "params.yaml"):
        (study / name).write_text("issue #13, session 6\n")
    (study / "report.md").write_text("# Report\n\n```yaml\n# issue #13 (docs/planner.md)\n```\n\nSession 6 ran it.\n")
    recorded = [f"docs/results/study/{name}" for name in
                ("meta.json", "trials.csv", "records.jsonl", "logs/planner.log", "params.yaml")]
    assert [hit for path in recorded for hit in scan_file(tmp_path, path)] == []
    assert [(hit.line, hit.what) for hit in scan_file(tmp_path, "docs/results/study/report.md")] == [
        (7, "a numbered work session")]


if __name__ == "__main__":  # the scan alone, without pytest: python3 tests/test_product_words.py
    found = scan_tree()
    print("\n".join(map(str, found)))
    print(f"{len(found)} hits", file=sys.stderr)
    sys.exit(1 if found else 0)
