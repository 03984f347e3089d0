"""The documentation holds together: every file it points to is in the repository, every
"docs/design.md §n" names a section that exists, the README is a manual (short, no diary), the
results table it shows is the committed benchmark's, and no code carries dates or machine names.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

pytestmark = pytest.mark.unit

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
DESIGN_DOC = REPO / "docs" / "design.md"
#: The team-internal notes the code once cited; the repository must not name them.
OUTSIDE_DESIGN_NOTES = re.compile(r"DESIGN[.]md")
README_MAX_LINES = 300
#: A date, a machine (the CPU models and VMs the stack was measured on), a time of day.
DATE = re.compile(r"\b20\d\d-[01]\d-[0-3]\d\b")
MACHINE = re.compile(r"\b(Xeon|EPYC|Ryzen|Threadripper)\b")
TIME_OF_DAY = re.compile(r"\b(at|from|by|until|since) ([01]?\d|2[0-3]):[0-5]\d\b")


def tracked(*patterns: str) -> list[Path]:
    names = subprocess.run(["git", "ls-files", "--", *patterns], cwd=REPO, check=True,
                           capture_output=True, text=True).stdout.split()
    return [REPO / name for name in names if (REPO / name).is_file()]


def design_sections() -> set[str]:
    return set(re.findall(r"^## (\d+)\.", DESIGN_DOC.read_text(), flags=re.M))


def test_design_document_cites_the_report():
    text = " ".join(DESIGN_DOC.read_text().replace("\n>", " ").split())
    assert "NSC 94-2213-E-030-011" in text
    assert "Intelligent control of an anti-lock braking system tracking" in text
    assert "Fu Jen Catholic University, 2006" in text


def test_every_design_reference_names_a_section_of_the_repository_design():
    sections = design_sections()
    assert {str(n) for n in range(1, 11)} <= sections
    files = tracked("*.py", "*.md", "*.yaml", "*.xml", "*.sh", "*.ini", "*.cfg")
    assert files
    for path in files:
        text = path.read_text(errors="replace")
        assert not OUTSIDE_DESIGN_NOTES.search(text), \
            f"{path} cites a design document outside the repository"
        for cited in re.findall(r"design\.md §(\d+)", text):
            assert cited in sections, f"{path} cites docs/design.md §{cited}, which does not exist"


def test_every_markdown_link_points_to_a_file_in_the_repository():
    for path in tracked("*.md"):
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", path.read_text()):
            if re.match(r"[a-z]+://", target):
                continue
            assert (path.parent / target).exists(), f"{path}: link to missing {target}"


def test_readme_is_a_manual_with_the_two_commands_first():
    lines = README.read_text().splitlines()
    assert len(lines) <= README_MAX_LINES
    first_screen = "\n".join(lines[:25])
    assert "scripts/run_stack.sh dry" in first_screen and "scripts/test.sh" in first_screen
    text = "\n".join(lines)
    assert not DATE.search(text) and not TIME_OF_DAY.search(text) and not MACHINE.search(text)


def test_no_code_or_doc_carries_a_date_a_time_of_day_or_a_machine():
    for path in tracked("*.py", "*.sh", "*.yaml", "*.xml", "*.cfg", "*.ini", "docs/*.md",
                        "*/README.md", "scripts/*/README.md"):
        if path == Path(__file__):
            continue  # this file names what it looks for
        text = path.read_text(errors="replace")
        for pattern in (DATE, MACHINE, TIME_OF_DAY):
            match = pattern.search(text)
            assert match is None, f"{path}: {match.group(0)!r}"


def test_readme_results_are_the_committed_benchmark_tables():
    """Every row of the README's results table is a row of bench_results/braking.md, and each
    table the README links exists with its machine and date."""
    readme = README.read_text()
    for linked in re.findall(r"\(bench_results/([\w.]+\.md)\)", readme):
        text = (REPO / "bench_results" / linked).read_text()
        assert re.match(r"Measured 20\d\d-\d\d-\d\dT", text), f"{linked} has no date line"
        assert " cores (" in text.splitlines()[0], f"{linked} does not name its machine"
    braking = (REPO / "bench_results" / "braking.md").read_text()
    rows = [line for line in readme.splitlines() if line.startswith("| ") and " graph " in line
            and line.split("|")[1].strip() in ("dry", "wet", "snow", "ice", "dry_to_ice",
                                                "ice_to_dry")]
    assert len(rows) == 6
    for row in rows:
        assert row in braking.splitlines(), f"README row not in bench_results/braking.md: {row}"
