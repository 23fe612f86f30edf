"""README and docs/ stay true to the code: the case-file reference (docs/case-files.md) is
generated from the schema, README gives the two set-up commands, and its links resolve."""
import re
from pathlib import Path

import pytest

from sphcli.case.reference import BEGIN, END, embedded_block

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
CASE_REFERENCE = ROOT / "docs" / "case-files.md"


def generated_block(text: str) -> str:
    a = text.index("\n", text.index(BEGIN)) + 1
    return text[a:text.index(END)]


def test_case_reference_in_docs_is_current():
    assert generated_block(CASE_REFERENCE.read_text()) == embedded_block(), (
        "docs/case-files.md's case-file reference is stale: run "
        "`python -m sphcli.case.reference docs/case-files.md`")


def test_a_stale_reference_is_detected():
    # The check above compares text: a changed default must show as a difference.
    text = CASE_REFERENCE.read_text().replace('`"wendland_c2"`', '`"cubic_spline"`', 1)
    assert generated_block(text) != embedded_block()


def test_readme_gives_the_two_setup_commands():
    text = README.read_text()
    assert "make run" in text and "make test" in text


def _relative_links(text: str) -> list[str]:
    targets = re.findall(r"\]\(([^)\s]+)\)", text)
    return [t for t in targets if not re.match(r"[a-z]+:", t) and not t.startswith("#")]


def test_readme_links_point_to_files_in_the_repository():
    # mkdocs --strict checks the links inside docs/; README is outside it, so check here.
    links = _relative_links(README.read_text())
    assert links, "README links into docs/"
    missing = [t for t in links if not (ROOT / t.split("#")[0]).exists()]
    assert not missing, f"README links to missing files: {missing}"


@pytest.mark.parametrize("path", [README, *sorted((ROOT / "docs").glob("*.md"))],
                         ids=lambda p: p.name)
def test_no_paths_that_only_exist_on_the_authors_machine(path):
    # Users have the repository, not the project's shared folder beside it.
    assert "../shared" not in path.read_text()
