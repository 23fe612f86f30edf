"""README stays true to the code: the case-file reference is generated from the schema."""
from pathlib import Path

from sphcli.case.reference import BEGIN, END, readme_block

README = Path(__file__).resolve().parents[1] / "README.md"


def test_case_reference_in_readme_is_current():
    text = README.read_text()
    a = text.index("\n", text.index(BEGIN)) + 1
    b = text.index(END)
    assert text[a:b] == readme_block(), (
        "README's case-file reference is stale: run `python -m sphcli.case.reference README.md`")


def test_readme_gives_the_two_setup_commands():
    text = README.read_text()
    assert "make run" in text and "make test" in text
