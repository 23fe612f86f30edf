"""What `sphcli check` says of a case's blocks and speeds (issue 12): blocks filled with a
whole number of spacings dx are reported with their requested and filled extent and volume
(and `run` says so in one warning line); the Mach estimate is the largest of sqrt(2 |g|
h_fluid), fluid.v_ref and the blocks' initial speeds, and names which one set it."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from sphcli.case import load_case
from sphcli.report import check_report, format_check
from sphcli.state import block_lattice, block_rounding
from timeouts import scaled

REPO = Path(__file__).resolve().parents[1]
CASE_2D = REPO / "cases" / "dam_break_2d.toml"  # one block 1 x 2 m at dx 0.02: no rounding
NO_G = ("forces.gravity=[0.0, 0.0]", "fluid.c0=20.0")


def _report(*sets: str) -> dict:
    return check_report(load_case(CASE_2D, sets))


def test_no_rounding_no_report():
    r = _report()
    assert r["blocks_rounded"] == {}
    assert "whole number of spacings" not in format_check(r)


def test_a_depth_not_a_multiple_of_dx_is_reported():
    # The example: a depth of 0.3556 at dx 0.01 is filled to 0.36.
    r = _report("particles.dx=0.01", "blocks.0.upper=[1.0, 0.3556]")
    b = r["blocks_rounded"]["blocks.0"]
    assert b["requested_extent"] == pytest.approx([1.0, 0.3556])
    assert b["filled_extent"] == pytest.approx([1.0, 0.36])
    assert b["requested_volume"] == pytest.approx(0.3556)
    assert b["filled_volume"] == pytest.approx(0.36)
    assert list(r["blocks_rounded"]) == ["blocks.0"]
    text = format_check(r)
    assert "blocks.0: extent 1 x 0.3556 m requested, 1 x 0.36 m filled" in text
    assert "(volume 0.3556 -> 0.36 m^2, +1.24 %)" in text


def test_the_filled_extent_is_what_the_lattice_fills():
    # Rounded down as well as up, per block and per axis: the report matches block_lattice.
    case = load_case(CASE_2D, ("particles.dx=0.03", "blocks.0.upper=[1.0, 2.0]"))
    b = block_rounding(case)["blocks.0"]
    x = block_lattice(case.blocks[0].lower, case.blocks[0].upper, 0.03)
    n_axis = [len(set(x[k].round(9))) for k in range(2)]
    assert b["filled_extent"] == pytest.approx([n * 0.03 for n in n_axis])
    assert b["filled_extent"][0] < 1.0 and b["filled_extent"][1] == pytest.approx(2.01)


def test_mach_from_gravity_names_it():
    r = _report()
    assert r["mach"] == pytest.approx(0.1)
    assert r["mach_source"].startswith("sqrt(2 |g| h_fluid)")
    assert r["mach_speed"] == pytest.approx((2 * 9.81 * 2.0) ** 0.5)


def test_zero_gravity_with_a_moving_block():
    # Without gravity the Mach estimate used to be 0 whatever the block's speed.
    r = _report(*NO_G, "blocks.0.velocity=[3.0, 4.0]")
    assert r["mach_speed"] == pytest.approx(5.0)
    assert r["mach"] == pytest.approx(0.25)
    assert r["mach_source"] == "blocks.0 initial speed (|velocity|)"
    assert r["warnings"] == []
    # Above 0.3: warned of, naming the block.
    r = _report(*NO_G, "blocks.0.velocity=[8.0, 0.0]")
    assert r["mach"] == pytest.approx(0.4)
    assert len(r["warnings"]) == 1 and r["warnings"][0].startswith("Mach 0.4 (blocks.0 initial")


def test_a_velocity_field_adds_its_amplitude():
    r = _report(*NO_G, "blocks.0.velocity=[1.0, 0.0]", "blocks.0.velocity_field=taylor_green",
                "blocks.0.amplitude=2.0")
    assert r["mach_speed"] == pytest.approx(3.0)
    assert r["mach_source"] == "blocks.0 initial speed (|velocity| + taylor_green amplitude)"


def test_the_largest_speed_sets_it():
    # Gravity gives 6.26 m/s; a block thrown at 10 m/s sets the estimate.
    r = _report("blocks.0.velocity=[10.0, 0.0]")
    assert r["mach_speed"] == pytest.approx(10.0)
    assert r["mach"] == pytest.approx(10.0 / r["c0"])
    assert r["mach_source"].startswith("blocks.0")
    # fluid.v_ref, when given, is a candidate too.
    r = _report("fluid.v_ref=20.0", "fluid.c0=100.0")
    assert (r["mach_speed"], r["mach_source"]) == (20.0, "fluid.v_ref")


def test_zero_gravity_all_at_rest_cannot_derive_mach():
    r = _report(*NO_G)
    assert r["mach"] == 0.0
    assert len(r["warnings"]) == 1 and "the Mach number cannot be derived" in r["warnings"][0]


def _sphcli(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sphcli.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=scaled(300))


def test_check_json_and_run_log_say_the_rounding(tmp_path):
    sets = ("--set", "particles.dx=0.1", "--set", "blocks.0.upper=[1.0, 0.37]")
    proc = _sphcli("check", CASE_2D, *sets, "--json")
    assert proc.returncode == 0, proc.stderr
    r = json.loads(proc.stdout)
    assert r["blocks_rounded"]["blocks.0"]["filled_extent"] == pytest.approx([1.0, 0.4])
    proc = _sphcli("run", CASE_2D, *sets, "--end-time", "0.01", "--threads", "1", "-o",
                   tmp_path / "run")
    assert proc.returncode == 0, proc.stderr
    log = (tmp_path / "run" / "run.log").read_text()
    lines = [ln for ln in log.splitlines() if "whole number of spacings dx" in ln]
    assert len(lines) == 1 and "blocks.0: extent 1 x 0.37 m requested, 1 x 0.4 m filled" \
        in lines[0]
    # The unrounded case says nothing of it.
    proc = _sphcli("run", CASE_2D, "--set", "particles.dx=0.1", "--end-time", "0.01",
                   "--threads", "1", "-o", tmp_path / "plain")
    assert proc.returncode == 0, proc.stderr
    assert "whole number of spacings" not in (tmp_path / "plain" / "run.log").read_text()
