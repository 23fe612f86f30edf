"""CLI usage details: bare `sphcli` prints the help, --executor's choices are the sweep's
registry, shell completion, validate's default output folder, and one key syntax: a key an
error message names is accepted by --set as it stands."""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from sphcli.case import CaseError, load_case_text

REPO = Path(__file__).resolve().parents[1]


def sphcli(*args, env=None, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sphcli", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=300,
                          env={**os.environ, **(env or {})})


@pytest.mark.parametrize("group", [[], ["cases"]])
def test_bare_command_prints_the_full_help_and_exits_2(group):
    proc = sphcli(*group)
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert proc.stderr.startswith(f"Usage: sphcli {' '.join(group)}".rstrip() + " [OPTIONS]")
    assert "Commands:" in proc.stderr and "sphcli: error" not in proc.stderr
    for sub in (["run", "check", "cases", "sweep", "validate"] if not group else ["list", "copy"]):
        assert re.search(rf"^  {sub}\s", proc.stderr, re.M), sub


def test_executor_choices_are_the_registry():
    from sphcli.cli import EXECUTORS
    from sphcli.sweep.executors import EXECUTORS as REGISTRY

    assert set(EXECUTORS) == set(REGISTRY)


def test_validate_writes_runs_validation_by_default():
    from sphcli.cli import cli

    (out,) = [p for p in cli.commands["validate"].params if p.name == "out"]
    assert Path(out.default) == Path("runs") / "validation"


def test_shell_completion():
    proc = sphcli(env={"_SPHCLI_COMPLETE": "bash_source"})
    assert proc.returncode == 0, proc.stderr
    assert "_sphcli_completion()" in proc.stdout and "complete -o nosort -F" in proc.stdout
    proc = sphcli(env={"_SPHCLI_COMPLETE": "bash_complete", "COMP_WORDS": "sphcli ca",
                       "COMP_CWORD": "1"})
    assert proc.returncode == 0 and proc.stdout.split() == ["plain,cases"], proc.stdout
    proc = sphcli(env={"_SPHCLI_COMPLETE": "bash_complete",
                       "COMP_WORDS": "sphcli sweep s.toml --executor ", "COMP_CWORD": "4"})
    assert proc.stdout.split() == ["plain,local", "plain,dask"], proc.stdout


BASE = """
[domain]
dimension = 2
lower = [0.0, 0.0]
upper = [2.0, 1.0]
[particles]
dx = 0.1
[time]
end = 0.1
[[blocks]]
lower = [0.0, 0.0]
upper = [1.0, 0.5]
"""
BODY = BASE + """
[[bodies]]
name = "paddle"
role = "obstacle"
lower = [1.5, 0.2]
upper = [1.7, 0.4]
[bodies.motion]
kind = "rotation"
"""


@pytest.mark.parametrize("text, broken, fix", [
    (BASE + "[[blocks]]\nlower = [1.0, 0.0]\nupper = [3.0, 0.5]\n", "blocks.1.upper",
     "[2.0, 0.5]"),
    (BODY, "bodies.0.motion.omega", "1.5"),
    (BASE.replace("upper = [1.0, 0.5]", "upper = [1.0, 0.5, 0.2]"), "blocks.0.upper",
     "[1.0, 0.5]"),
])
def test_the_key_an_error_names_is_accepted_by_set(text, broken, fix):
    with pytest.raises(CaseError) as e:
        load_case_text(text, file="case.toml")
    key = re.match(r"case\.toml:\d+: ([^:]+): ", str(e.value)).group(1)
    assert key == broken == e.value.key
    load_case_text(text, file="case.toml", overrides=[f"{key}={fix}"])


def test_the_key_an_error_names_is_accepted_by_set_on_the_command_line(tmp_path):
    case = tmp_path / "case.toml"
    case.write_text(BODY)
    proc = sphcli("check", case)
    assert proc.returncode == 2
    key = re.search(r"case\.toml:\d+: ([^:]+): rotation needs a non-zero omega",
                    proc.stderr).group(1)
    proc = sphcli("check", case, "--set", f"{key}=1.5")
    assert proc.returncode == 0, proc.stderr
