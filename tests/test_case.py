"""Case-file loading: validation messages, line numbers, overrides, round trip."""
import pytest

from sphcli.case import Case, CaseError, case_to_dict, case_to_toml, load_case, load_case_text
from sphcli.case.reference import reference_markdown
from sphcli.case.schema import Block, Monaghan

MINIMAL = """\
[domain]
dimension = 2
lower = [0.0, 0.0]
upper = [4.0, 3.0]
[particles]
dx = 0.02
[time]
end = 1.0
[[blocks]]
lower = [0.0, 0.0]
upper = [1.0, 2.0]
"""


def write(tmp_path, text, name="case.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def error_of(text, overrides=(), file="case.toml"):
    with pytest.raises(CaseError) as info:
        load_case_text(text, file=file, overrides=overrides)
    return info.value


def test_minimal_2d_case_loads(tmp_path):
    case = load_case(write(tmp_path, MINIMAL, "dam_break.toml"))
    assert isinstance(case, Case)
    assert case.domain.dimension == 2
    assert case.domain.upper == (4.0, 3.0)
    assert case.particles.dx == 0.02
    assert case.particles.kernel == "wendland_c2"
    assert case.blocks == (Block(lower=(0.0, 0.0), upper=(1.0, 2.0)),)
    assert case.viscosity.monaghan == Monaghan(alpha=0.02)
    assert case.forces.gravity is None
    assert case.meta.name == "dam_break"


def test_ints_become_floats_and_explicit_name_kept():
    text = MINIMAL.replace("upper = [4.0, 3.0]", "upper = [4, 3]") + '[meta]\nname = "x"\n'
    case = load_case_text(text, file="other.toml")
    assert case.domain.upper == (4.0, 3.0)
    assert all(isinstance(v, float) for v in case.domain.upper)
    assert case.meta.name == "x"


def test_integral_float_accepted_as_int():
    case = load_case_text(MINIMAL.replace("dimension = 2", "dimension = 2.0"))
    assert case.domain.dimension == 2 and isinstance(case.domain.dimension, int)


def test_syntax_error_reports_line():
    err = error_of(MINIMAL.replace("dx = 0.02", "dx = = 0.02"))
    assert err.file == "case.toml" and err.line == 6
    assert str(err).startswith("case.toml:6: TOML syntax error: ")


def test_unknown_key_lists_allowed_keys():
    err = error_of(MINIMAL.replace("dx = 0.02", "dx = 0.02\nkernal = 'x'"))
    assert str(err) == ("case.toml:7: particles.kernal: unknown key "
                        "(allowed: dx, kernel, density_kernel, gradient_kernel, density, gradient, h_over_dx, jitter, seed, search)")
    assert err.key == "particles.kernal" and err.line == 7


def test_unknown_table():
    err = error_of(MINIMAL + "[fluidd]\nrho0 = 1.0\n")
    assert str(err).startswith("case.toml:12: fluidd: unknown key (allowed: domain, particles,")


def test_wrong_type_string_for_number():
    err = error_of(MINIMAL.replace("end = 1.0", 'end = "1.0"'))
    assert str(err) == "case.toml:8: time.end: expected a number, got string"


def test_bool_is_not_a_number():
    err = error_of(MINIMAL + "[output]\ncompression = true\n")
    assert str(err) == "case.toml:13: output.compression: expected an integer, got boolean true"


def test_non_integral_float_rejected_as_int():
    err = error_of(MINIMAL + "[output]\ncompression = 1.5\n")
    assert str(err) == "case.toml:13: output.compression: expected an integer, got float 1.5"


def test_out_of_range_exclusive_bound():
    err = error_of(MINIMAL.replace("dx = 0.02", "dx = 0"))
    assert str(err) == "case.toml:6: particles.dx: must be > 0 (allowed: > 0)"


def test_out_of_range_two_bounds():
    err = error_of(MINIMAL.replace("dx = 0.02", "dx = 0.02\nh_over_dx = 5.0"))
    assert str(err) == ("case.toml:7: particles.h_over_dx: 5.0 is out of range "
                        "(allowed: 1 <= value <= 4)")


def test_bad_choice_for_dimension():
    err = error_of(MINIMAL.replace("dimension = 2", "dimension = 4"))
    assert str(err) == "case.toml:2: domain.dimension: invalid value 4 (allowed: 2, 3)"


def test_bad_choice_from_registry():
    pytest.importorskip("sphcli.kernels")
    err = error_of(MINIMAL.replace("dx = 0.02", 'dx = 0.02\nkernel = "nope"'))
    assert err.line == 7 and err.key == "particles.kernel"
    assert "wendland_c2" in err.allowed
    assert str(err).startswith('case.toml:7: particles.kernel: invalid value "nope" (allowed: ')


def test_wrong_vector_length():
    err = error_of(MINIMAL.replace("upper = [1.0, 2.0]", "upper = [1.0, 2.0, 3.0]"))
    assert str(err) == ("case.toml:11: blocks.0.upper: expected 2 components "
                        "(domain.dimension = 2), got 3")


def test_missing_required_key_points_at_table_header():
    err = error_of(MINIMAL.replace("dx = 0.02\n", ""))
    assert str(err) == "case.toml:5: particles.dx: missing required key"


def test_missing_required_table_has_no_line():
    err = error_of(MINIMAL.replace("[time]\nend = 1.0\n", ""))
    assert str(err) == "case.toml: time: missing required table"
    assert err.line is None


def test_missing_blocks():
    err = error_of(MINIMAL.split("[[blocks]]")[0])
    assert str(err) == "case.toml: blocks: missing required array of tables [[blocks]]"


def test_second_block_outside_domain_reports_its_line():
    text = MINIMAL + "[[blocks]]\nlower = [2.0, 0.0]\nupper = [5.0, 1.0]\n"
    err = error_of(text)
    assert err.key == "blocks.1.upper" and err.line == 14
    assert str(err) == ("case.toml:14: blocks.1.upper: block lies outside the domain "
                        "(domain.upper = [4.0, 3.0])")


def test_block_lower_not_below_upper():
    err = error_of(MINIMAL.replace("upper = [1.0, 2.0]", "upper = [1.0, 0.0]"))
    assert err.key == "blocks.0.upper" and err.line == 11


def test_domain_lower_not_below_upper():
    err = error_of(MINIMAL.replace("upper = [4.0, 3.0]", "upper = [4.0, 0.0]"))
    assert err.key == "domain.upper" and err.line == 4


def test_container_lower_not_below_upper():
    err = error_of(MINIMAL + "[container]\nlower = [5.0, 0.0]\n")
    assert err.key == "container.lower" and err.line == 13


def test_lines_for_dotted_and_inline_tables():
    # Top-level dotted key and inline table must come before any [table] header.
    text = ("time.end = 1.0\n"
            "particles = { dx = 0.02, kernel = 7 }\n"
            + MINIMAL.replace("[particles]\ndx = 0.02\n[time]\nend = 1.0\n", ""))
    err = error_of(text)
    assert str(err) == "case.toml:2: particles.kernel: expected a string, got integer"
    err = error_of(text.replace("time.end = 1.0", "time.end = -1.0")
                   .replace("kernel = 7", "kernel = 'wendland_c2'"))
    assert str(err) == "case.toml:1: time.end: must be > 0 (allowed: > 0)"


def test_lines_in_multiline_array_of_inline_tables():
    text = (
        "blocks = [\n"
        "  { lower = [0.0, 0.0], upper = [1.0, 1.0] },  # first\n"
        "  { lower = [0.0, 0.0], upper = [\n"
        "      9.0, 1.0] },\n"
        "]\n"
    ) + MINIMAL.split("[[blocks]]")[0]
    err = error_of(text)
    assert err.key == "blocks.1.upper" and err.line == 3


def test_multiline_string_does_not_confuse_locator():
    text = '[meta]\ndescription = """\nend = 3\n[time]\n"""\n' + MINIMAL.replace("end = 1.0", "end = 0")
    err = error_of(text)
    assert err.key == "time.end" and err.line == 13


def test_overrides_apply_before_validation():
    case = load_case_text(MINIMAL, overrides=[
        "time.end=0.5",
        "particles.kernel=cubic_spline",  # bare string
        'meta.name="run1"',
        "blocks.0.lower=[0.5, 0]",
        "blocks.1.lower=[2, 0]",  # appends a block
        "blocks.1.upper=[3, 1]",
        "forces.gravity=[0, -1]",
        "viscosity.monaghan.alpha=0",
    ])
    assert case.time.end == 0.5
    assert case.particles.kernel == "cubic_spline"
    assert case.meta.name == "run1"
    assert case.blocks[0].lower == (0.5, 0.0)
    assert case.blocks[1] == Block(lower=(2.0, 0.0), upper=(3.0, 1.0))
    assert case.forces.gravity == (0.0, -1.0)
    assert case.viscosity.monaghan.alpha == 0.0


def test_override_errors_name_set():
    err = error_of(MINIMAL, ["time.end=0"])
    assert str(err) == "--set: time.end: must be > 0 (allowed: > 0)"
    assert err.file == "--set" and err.line is None


def test_override_unknown_key():
    err = error_of(MINIMAL, ["particles.kernal=x"])
    assert str(err) == "--set: particles.kernal: unknown key (allowed: dx, kernel, density_kernel, gradient_kernel, density, gradient, h_over_dx, jitter, seed, search)"


def test_override_dimension_blames_set_for_vector_lengths():
    err = error_of(MINIMAL, ["domain.dimension=3"])
    assert str(err) == ("--set: domain.lower: expected 3 components "
                        "(domain.dimension = 3), got 2")


def test_override_block_outside_domain_and_bad_index():
    err = error_of(MINIMAL, ["blocks.0.upper=[9, 1]"])
    assert err.file == "--set" and err.key == "blocks.0.upper"
    err = error_of(MINIMAL, ["blocks.3.lower=[0, 0]"])
    assert str(err) == "--set: blocks.3: index out of range (allowed: 0 <= index <= 1)"
    err = error_of(MINIMAL, ["blocks.1.lower=[0, 0]"])
    assert str(err) == "--set: blocks.1.upper: missing required key"
    err = error_of(MINIMAL, ["time.end.x=1"])
    assert str(err) == "--set: time.end: is a value, not a table"
    err = error_of(MINIMAL, ["time.end"])
    assert str(err) == "--set: time.end: expected KEY=VALUE"


def test_file_errors_still_name_the_file_with_overrides():
    err = error_of(MINIMAL.replace("dx = 0.02", "dx = -1"), ["time.end=0.5"])
    assert str(err) == "case.toml:6: particles.dx: must be > 0 (allowed: > 0)"


def test_round_trip(tmp_path):
    text = MINIMAL + (
        "[[blocks]]\nlower = [2.0, 0.0]\nupper = [3.0, 1.0]\nvelocity = [1.0, 0.0]\n"
        "[fluid]\nc0 = 20.0\n[forces]\ngravity = [0.0, -9.81]\n[output]\nformats = []\n"
    )
    case = load_case(write(tmp_path, text))
    dumped = case_to_toml(case)
    assert "None" not in dumped and "v_ref" not in dumped
    again = load_case_text(dumped, file="resolved.toml")
    assert again == case
    assert case_to_dict(again)["blocks"][1]["velocity"] == [1.0, 0.0]


def test_reference_markdown_covers_every_table():
    md = reference_markdown()
    for header in ("[domain]", "[particles]", "[time]", "[[blocks]]", "[fluid]",
                   "[viscosity.monaghan]", "[container]", "[output]", "[meta]", "[forces]"):
        assert f"## `{header}`" in md
    assert "| `h_over_dx` | float | `2.0` | - | 1 <= value <= 4 |" in md
    assert "\\|v\\|max" in md  # pipes in docs are escaped


# --- files that are not case files (issue 11, defect 8) --------------------------------

def _load_error(path) -> str:
    with pytest.raises(CaseError) as info:
        load_case(path)
    return str(info.value)


def test_binary_case_file_is_one_error_naming_the_file(tmp_path):
    path = tmp_path / "case.toml"
    path.write_bytes(MINIMAL.encode() + b"\x00\x01\x02\xff\xfe binary tail")
    msg = _load_error(path)
    assert msg.startswith(f"{path}:"), msg
    assert "binary file" in msg


def test_latin1_case_file_names_the_line_and_byte(tmp_path):
    path = tmp_path / "case.toml"
    path.write_bytes(("[meta]\ndescription = \"caf\xe9\"\n" + MINIMAL).encode("latin-1"))
    msg = _load_error(path)
    assert msg.startswith(f"{path}:2: not UTF-8 text: byte 0xe9 in column 19"), msg
    assert "save the case file as UTF-8" in msg


def test_utf8_byte_order_mark_is_accepted(tmp_path):
    path = tmp_path / "case.toml"
    path.write_bytes(b"\xef\xbb\xbf" + MINIMAL.encode())
    assert load_case(path).particles.dx == 0.02


def test_device_is_refused_without_reading_it():
    """/dev/zero never ends: it must be refused at once, not read into memory."""
    msg = _load_error("/dev/zero")
    assert msg == ("/dev/zero: not a regular file (a device): a case file must be a text "
                   "file")


def test_directory_and_fifo_are_refused(tmp_path):
    assert _load_error(tmp_path) == f"{tmp_path}: cannot read case file: Is a directory"
    import os

    fifo = tmp_path / "pipe.toml"
    os.mkfifo(fifo)  # no writer: opening it must not hang
    assert "not a regular file (a pipe)" in _load_error(fifo)


def test_huge_case_file_is_refused(tmp_path):
    from sphcli.textfile import CASE_LIMIT

    path = tmp_path / "case.toml"
    with open(path, "wb") as f:
        f.write(MINIMAL.encode())
        f.write(b"#" * CASE_LIMIT)
    msg = _load_error(path)
    assert "too large for a case file" in msg and "at most 4 MiB" in msg


def test_nul_in_a_string_is_refused_with_the_key():
    err = error_of(MINIMAL + '[meta]\nname = "dam\\u0000break"\n')
    assert err.key == "meta.name" and err.line == 13
    assert "NUL character" in str(err)
    err = error_of(MINIMAL + '[output]\nformats = ["vtkhdf\\u0000"]\n')
    assert err.key == "output.formats" and "NUL" in str(err)


# --- blocks that fill nothing or overlap (issue 11, defect 8) -------------------------

def test_block_thinner_than_half_dx_fills_nothing_and_is_refused():
    err = error_of(MINIMAL.replace("upper = [1.0, 2.0]", "upper = [1.0, 0.009]"))
    assert err.key == "blocks.0.upper" and err.line == 11
    assert "fills no particle" in str(err) and "thick along y" in str(err)


def test_identical_blocks_are_refused():
    text = MINIMAL + "[[blocks]]\nlower = [0.0, 0.0]\nupper = [1.0, 2.0]\n"
    err = error_of(text)
    assert err.key == "blocks.1" and err.line == 12
    assert "lies wholly inside blocks.0" in str(err)


def test_overlapping_blocks_fill_each_site_once():
    """Two blocks that overlap: the overlap is filled once (by the first), so no two
    particles coincide, and the count is that of the union."""
    import numpy as np

    from sphcli.state import initial_state

    text = MINIMAL + "[[blocks]]\nlower = [0.5, 1.0]\nupper = [1.5, 2.5]\n"
    case = load_case_text(text)
    s = initial_state(case)
    # blocks.0: 50 x 100 sites; blocks.1: 50 x 75, of which 25 x 50 lie in blocks.0
    assert s.pos.shape[1] == 50 * 100 + 50 * 75 - 25 * 50
    assert s.merged == {"blocks.1": 25 * 50}
    sites = np.round(s.pos.T / 0.01).astype(np.int64)
    assert len(np.unique(sites, axis=0)) == sites.shape[0]


def test_block_outside_the_container_box_is_refused():
    text = MINIMAL + "[container]\nlower = [2.0, 0.0]\nupper = [4.0, 3.0]\n"
    err = error_of(text)
    assert err.key == "blocks.0" and "wholly outside the [container] box" in str(err)


def test_block_pressure_hydrostatic_accepted_and_default_none():
    assert load_case_text(MINIMAL).blocks[0].pressure == "none"
    case = load_case_text(MINIMAL + 'pressure = "hydrostatic"\n')
    assert case.blocks[0].pressure == "hydrostatic"
    assert "pressure = \"hydrostatic\"" in case_to_toml(case)


def test_block_pressure_bad_name_lists_the_fields():
    e = error_of(MINIMAL + 'pressure = "hydrostatc"\n')
    assert str(e).startswith("case.toml:12: blocks.0.pressure: invalid value \"hydrostatc\"")
    assert e.allowed == "hydrostatic, none, or an expression in x, y"  # docs/expressions.md


def test_block_pressure_refused_on_a_boundary_block():
    text = MINIMAL + '[[blocks]]\nkind = "boundary"\nlower = [0.0, -0.06]\n' \
        'upper = [1.0, 0.0]\npressure = "hydrostatic"\n'
    e = error_of(text.replace("lower = [0.0, 0.0]\nupper = [4.0, 3.0]",
                              "lower = [0.0, -0.06]\nupper = [4.0, 3.0]"))
    assert e.key == "blocks.1.pressure" and e.line == 16
    assert "for fluid blocks" in e.message and e.allowed == '"none" for a boundary block'


def test_block_pressure_hydrostatic_refused_without_gravity():
    e = error_of(MINIMAL + 'pressure = "hydrostatic"\n[forces]\ngravity = [0.0, 0.0]\n')
    assert e.key == "blocks.0.pressure" and e.line == 12
    assert "needs gravity" in e.message and e.allowed == '"none" without gravity'
    # from --set, the error names the override
    e = error_of(MINIMAL + "[forces]\ngravity = [0.0, 0.0]\n",
                 overrides=["blocks.0.pressure=hydrostatic"])
    assert e.file == "--set" and e.key == "blocks.0.pressure"
