"""Expressions in case files (sphcli.expressions): initial velocity and pressure fields of
blocks in x, y(, z), body motions in t; the evaluator's safety, the loader's errors (FILE:LINE,
through `sphcli run` too: exit 2, nothing written), and `sphcli check`'s listing."""
from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sphcli.bodies import resolve_bodies
from sphcli.bodies.motion import MOTIONS
from sphcli.case import CaseError, case_to_toml, load_case_text
from sphcli.expressions import ExpressionError, TimeMotion, compile_expression
from sphcli.model import derive
from sphcli.report import check_report, format_check
from sphcli.state import FLUID, initial_state
from timeouts import scaled

REPO = Path(__file__).resolve().parents[1]

BOX = """\
[domain]
dimension = 2
lower = [-0.5, -0.5]
upper = [0.5, 0.5]
[particles]
dx = 0.05
[fluid]
c0 = 20.0
[forces]
gravity = [0.0, 0.0]
[time]
end = 1.0
[[blocks]]
lower = [-0.2, -0.3]
upper = [0.2, 0.3]
"""
KEY_LINE = 16  # the line of a key appended to BOX (the block's)


def error_of(text, overrides=()):
    with pytest.raises(CaseError) as info:
        load_case_text(text, file="case.toml", overrides=overrides)
    return info.value


def fluid(case):
    s = initial_state(case)
    f = s.kind == FLUID
    return s.pos[:, f], s.vel[:, f], s.rho[f]


# ---- the evaluator ----------------------------------------------------------------------

@pytest.mark.parametrize("text,says", [
    ("__import__('os')", "unknown function '__import__'"),
    ("__import__('os').system('true')", "attribute access"),
    ("x.real", "attribute access (.) not allowed"),
    ("np.sin(x)", "only the math functions may be called"),
    ("open(x)", "unknown function 'open'"),
    ("eval('1')", "unknown function 'eval'"),
    ("sum(x)", "unknown function 'sum'"),  # numexpr's reductions would mix the particles
    ("x[0]", "subscripts ([]) not allowed"),
    ("lambda: 1", "lambda not allowed"),
    ("'a'", "strings are not allowed"),
    ("[x, y]", "lists not allowed"),
    ("x if x > 0 else 0", "use where(condition, a, b)"),
    ("(y := 1)", "assignment (:=) not allowed"),
    ("1j * x", "the constant 1j is not allowed"),
    ("r + 1", "unknown name 'r'"),
    ("sin", "unknown name 'sin' (a function: call it"),
    ("sin(x, y)", "sin() takes 1 argument(s), got 2"),
    ("x +", "syntax error"),
    ("", "empty expression"),
    ("x & y", "and of (number, number) is not defined; logical & | ~ and where() take "
     "comparisons"),
    ("where(x, 1, 2)", "where of (number, number, number) is not defined"),
    ("1" + "0" * 400, "is not finite as a float"),
    ("1e999 * x", "the number inf is not finite"),
    ("x // 2", "the operator // is not allowed"),
    ("x ^ y", "the operator ^ is not allowed"),
    ("x is y", "the comparison Is is not allowed"),
    ("-" * 900 + "1", "cannot be evaluated: too many nested parentheses"),
    ("x" * 1001, "more than 1000"),
])
def test_the_evaluator_refuses_what_is_not_arithmetic(text, says):
    with pytest.raises(ExpressionError) as e:
        compile_expression(text, ("x", "y"))
    assert says in str(e.value)


def test_the_evaluator_names_what_is_allowed():
    with pytest.raises(ExpressionError) as e:
        compile_expression("q", ("t",))
    assert e.value.allowed.startswith("t, pi, e and the functions abs, arccos")
    assert "where" in e.value.allowed and "sin" in e.value.allowed


def test_comparisons_logic_constants_and_where():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    f = compile_expression("where(1 <= t < 3 and not t == 2, pi, e)", ("t",))
    np.testing.assert_array_equal(f(t=t), [math.e, math.pi, math.e, math.e])
    assert compile_expression("2", ("t",))(t=t).tolist() == [2.0] * 4  # a constant broadcasts
    assert compile_expression("7 / 2", ("t",))(t=t)[0] == 3.5  # no integer division


@pytest.mark.parametrize("text,exact", [
    ("0.3*sin(2*pi*t/1.3 + 0.4)", lambda t: 0.3 * 2 * np.pi / 1.3 * np.cos(2 * np.pi * t / 1.3 + 0.4)),
    ("exp(-t)*cos(3*t)", lambda t: -np.exp(-t) * np.cos(3 * t) - 3 * np.exp(-t) * np.sin(3 * t)),
    ("t**3 / (1 + t**2)", lambda t: (3 * t**2 * (1 + t**2) - 2 * t**4) / (1 + t**2) ** 2),
    ("sqrt(1 + t) + log(2 + t) + arctan(t) + tanh(t) + abs(t - 1)",
     lambda t: 0.5 / np.sqrt(1 + t) + 1 / (2 + t) + 1 / (1 + t**2) + 1 / np.cosh(t) ** 2
     + np.sign(t - 1)),
    ("2**t + hypot(t, 1) + arctan2(t, 2) + minimum(t, 1)",
     lambda t: np.log(2) * 2**t + t / np.hypot(t, 1) + 2 / (4 + t**2) + (t <= 1)),
    ("0.05*sin(2*pi*t/1.2)*(t < 3.6)",
     lambda t: 0.05 * 2 * np.pi / 1.2 * np.cos(2 * np.pi * t / 1.2) * (t < 3.6)),
])
def test_derivatives_are_exact(text, exact):
    t = np.linspace(0.013, 5.0, 101)
    d = compile_expression(text, ("t",)).derivative("t")
    np.testing.assert_allclose(d(t=t), exact(t), rtol=1e-12, atol=1e-12)


# ---- block velocity ---------------------------------------------------------------------

def test_a_linear_velocity_field_matches_the_formula_at_every_particle():
    case = load_case_text(BOX + 'velocity = ["-100*x + 3*y", "100*y - 1"]\n')
    x, v, _ = fluid(case)
    assert x.shape[1] == 8 * 12
    np.testing.assert_allclose(v[0], -100 * x[0] + 3 * x[1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(v[1], 100 * x[1] - 1, rtol=0, atol=1e-12)


def test_velocity_mixes_numbers_and_expressions_and_adds_to_the_field():
    text = BOX + 'velocity = [0.5, "x*y"]\nvelocity_field = "taylor_green"\n'
    x, v, _ = fluid(load_case_text(text))
    k = 2 * np.pi
    np.testing.assert_allclose(v[0], 0.5 - np.cos(k * x[0]) * np.sin(k * x[1]), atol=1e-12)
    np.testing.assert_allclose(v[1], x[0] * x[1] + np.sin(k * x[0]) * np.cos(k * x[1]),
                               atol=1e-12)
    # the case round-trips with its expressions (the run's case.toml)
    again = load_case_text(case_to_toml(load_case_text(text)))
    assert again.blocks[0].velocity == (0.5, "x*y")


def test_velocity_in_3d_uses_z():
    text = BOX.replace("dimension = 2", "dimension = 3").replace(
        "[-0.5, -0.5]", "[-0.5, -0.5, -0.5]").replace("[0.5, 0.5]", "[0.5, 0.5, 0.5]").replace(
        "[0.0, 0.0]", "[0.0, 0.0, 0.0]").replace("[-0.2, -0.3]", "[-0.2, -0.3, -0.1]").replace(
        "[0.2, 0.3]", "[0.2, 0.3, 0.1]")
    x, v, _ = fluid(load_case_text(text + 'velocity = ["z", 0, "-x"]\n'))
    np.testing.assert_allclose(v[0], x[2], atol=1e-15)
    np.testing.assert_allclose(v[2], -x[0], atol=1e-15)


def test_check_uses_the_fields_peak_speed_and_lists_the_expressions():
    case = load_case_text(BOX + 'velocity = ["-10*y", "10*x"]\n'
                          'pressure = "500*(0.09 - x**2 - y**2)"\n')
    r = check_report(case)
    # |v| = 10 r, largest at the lattice's corner sites (0.175, 0.275)
    assert r["mach_speed"] == pytest.approx(10 * math.hypot(0.175, 0.275), rel=1e-12)
    assert r["expressions"] == {"blocks.0.velocity": "[-10*y, 10*x]",
                                "blocks.0.pressure": "500*(0.09 - x**2 - y**2)"}
    text = format_check(r)
    assert "expressions\n  blocks.0.velocity    [-10*y, 10*x]\n" in text


# ---- block pressure ---------------------------------------------------------------------

@pytest.mark.parametrize("eos", ["tait", "linear"])
def test_a_pressure_expression_gives_the_inverse_eos_density(eos):
    """rho = EOS^-1(p) at each particle: the forward equation of state of the density gives
    back the expression's p (fluid.background_pressure comes on top, as for hydrostatic)."""
    import sphcli.physics.eos as eos_module

    text = BOX.replace("c0 = 20.0\n", f'c0 = 20.0\neos = "{eos}"\nbackground_pressure = 100.0\n')
    case = load_case_text(text + 'pressure = "2000*x + 500*cos(pi*y)"\n')
    x, _, rho = fluid(case)
    p = 2000 * x[0] + 500 * np.cos(np.pi * x[1])
    m = derive(case)
    forward = getattr(eos_module, m.combination.eos_func)
    back = np.array([forward(r, m.eos_params) for r in rho]) - m.eos_params.background
    np.testing.assert_allclose(back, p, rtol=0, atol=1e-9 * 2500)
    assert rho.min() < 1000.0 < rho.max()
    # the sites stay on the lattice as placed
    np.testing.assert_array_equal(x, fluid(load_case_text(text))[0])


def test_a_hydrostatic_expression_agrees_with_the_hydrostatic_start():
    """p = rho0 g (H - y) at the lattice sites is the hydrostatic start's pressure (its
    depth is below the lattice's top face, here y = H = 0.3): the densities agree to
    rounding. The hydrostatic start also compresses the lattice along gravity (the sites
    sink by at most g D^2 / (2 c0^2), D the depth); the expression leaves it as placed."""
    g, c0, depth = 9.81, 20.0, 0.6
    base = BOX.replace("gravity = [0.0, 0.0]", f"gravity = [0.0, -{g}]")
    hyd = load_case_text(base + 'pressure = "hydrostatic"\n')
    expr = load_case_text(base + f'pressure = "1000*{g}*(0.3 - y)"\n')
    xh, _, rh = fluid(hyd)
    xe, _, re = fluid(expr)
    np.testing.assert_allclose(re, rh, rtol=1e-14)
    assert re.max() > 1000.0 * (1 + 0.9 * g * depth / c0**2 / 7)  # a real compression (tait)
    np.testing.assert_array_equal(xe[0], xh[0])
    sink = xe[1] - xh[1]
    assert sink.min() >= 0.0 and sink.max() <= g * depth**2 / (2 * c0**2) * 1.01
    assert sink.max() > 0.5 * g * depth**2 / (2 * c0**2)


# ---- motion -----------------------------------------------------------------------------

SLOSH = (REPO / "cases" / "sloshing_rotating_2d.toml").read_text()


def _bodies(text):
    case = load_case_text(text)
    return case, resolve_bodies(case, (False, False))[0].motion


def test_an_expression_motion_reproduces_the_oscillation():
    osc = SLOSH.replace("angle_amplitude = 0.1396  # 8 degrees",
                        "angle_amplitude = 0.1396\ntranslation_amplitude = [0.02, -0.01]\n"
                        "phase = 0.4")
    w = "2*pi*t/1.40 + 0.4"
    expr = SLOSH.replace('kind = "oscillation"', 'kind = "expression"').replace(
        "angle_amplitude = 0.1396  # 8 degrees",
        f'angle = "0.1396*sin({w})"\ndisplacement = ["0.02*sin({w})", "-0.01*sin({w})"]')
    _, a = _bodies(osc)
    case, b = _bodies(expr)
    assert b.kind == "expression"
    for t in np.linspace(0.0, 5.0, 37):
        p, q = MOTIONS["oscillation"].pose(a, t), MOTIONS["expression"].pose(b, t)
        for u, v in ((p.X, q.X), (p.R, q.R), (p.V, q.V), (p.omega, q.omega)):
            np.testing.assert_allclose(v, u, rtol=0, atol=1e-13)
        assert q.angle == pytest.approx(p.angle, abs=1e-15)
    assert "bodies.0.motion.angle" in check_report(case)["expressions"]


def test_the_motion_velocity_is_the_derivative_of_the_oscillation():
    tm = TimeMotion.build("0.05*sin(2*pi*t/1.2)*(t < 3.6)", (0.0, "0.01*cos(3*t)"), 2)
    for t in (0.0, 0.3, 1.7, 3.59, 3.61, 4.0):
        angle, shift, rate, vel = tm.at(t)
        on = t < 3.6
        assert rate == pytest.approx(0.05 * 2 * math.pi / 1.2 * math.cos(2 * math.pi * t / 1.2)
                                     * on, abs=1e-14)
        assert vel[1] == pytest.approx(-0.03 * math.sin(3 * t), abs=1e-15)
        assert vel[0] == 0.0 and shift[0] == 0.0
        assert shift[1] == pytest.approx(0.01 * (math.cos(3 * t) - 1.0), abs=1e-15)
    # relative to the start: a cosine's displacement is 0 at t = 0
    assert tm.at(0.0)[1][1] == 0.0


def test_a_motion_expression_costs_microseconds_a_step():
    case, spec = _bodies(SLOSH.replace('kind = "oscillation"', 'kind = "expression"').replace(
        "angle_amplitude = 0.1396  # 8 degrees",
        'angle = "0.1396*sin(2*pi*t/1.4)*(t < 4.2)"\ndisplacement = ["0.01*sin(t)", 0]'))
    pose = MOTIONS["expression"].pose
    n = 2000
    start = time.perf_counter()
    for k in range(n):
        pose(spec, 1e-3 * k)
    per_call = (time.perf_counter() - start) / n
    print(f"expression pose: {per_call * 1e6:.1f} us per call")
    assert per_call < scaled(2e-3)  # a step of the smallest shipped case takes milliseconds


# ---- errors through the loader ----------------------------------------------------------

MOTION_BASE = SLOSH.replace('kind = "oscillation"', 'kind = "expression"').replace(
    "angle_amplitude = 0.1396  # 8 degrees", "ANGLE")
ANGLE_LINE = MOTION_BASE.splitlines().index("ANGLE") + 1


@pytest.mark.parametrize("extra,key,says", [
    ('velocity = ["-100*r", 0]', "blocks.0.velocity",
     "component 0: unknown name 'r' (allowed: x, y, pi, e and the functions abs,"),
    ('velocity = ["z", 0]', "blocks.0.velocity", "component 0: unknown name 'z' (allowed: x, y,"),
    ('velocity = ["-100*x +", 0]', "blocks.0.velocity", "component 0: syntax error"),
    ('velocity = ["x.real", 0]', "blocks.0.velocity", "attribute access (.) not allowed"),
    ('velocity = [0, "__import__(\'os\')"]', "blocks.0.velocity",
     "component 1: unknown function '__import__'"),
    ('velocity = ["system(x)", 0]', "blocks.0.velocity", "unknown function 'system'"),
    ('velocity = ["-100*x"]', "blocks.0.velocity",
     "expected 2 components (domain.dimension = 2), got 1"),
    ('velocity = ["x", 0, "y"]', "blocks.0.velocity", "expected 2 components"),
    ('velocity = [true, 0]', "blocks.0.velocity",
     "component 0 must be a number or an expression (a string), got boolean"),
    ('velocity = ["1/floor(x)", 0]', "blocks.0.velocity",
     'component 0 "1/floor(x)" is inf at the lattice site x = 0.025, y = -0.275'),
    ('velocity = ["sqrt(x)", 0]', "blocks.0.velocity", 'component 0 "sqrt(x)" is nan at the '
     "lattice site x = -0.175, y = -0.275 (allowed: an expression finite over the block)"),
    ('pressure = "log(x)"', "blocks.0.pressure", '"log(x)" is nan at the lattice site'),
    ('pressure = "hydrostatc"', "blocks.0.pressure", 'invalid value "hydrostatc": neither one '
     "of the named values nor an expression in x, y: unknown name 'hydrostatc' (allowed: "
     "hydrostatic, none, or an expression in x, y)"),
    ('pressure = "x.y"', "blocks.0.pressure", "attribute access"),
    ('pressure = "-1e9"', "blocks.0.pressure", '"-1e9" reaches p = -1e+09 Pa, where the '
     "inverse equation of state (tait) gives the density 0"),
])
def test_block_expression_errors_name_file_line_and_key(extra, key, says):
    e = error_of(BOX + extra + "\n")
    assert e.key == key and e.line == KEY_LINE, str(e)
    assert says in str(e), str(e)
    assert str(e).startswith(f"case.toml:{e.line}: {key}: ")


@pytest.mark.parametrize("angle,key,says", [
    ('angle = "0.1*sin(2*pi*t/T)"', "angle", "unknown name 'T' (allowed: t, pi, e and the "),
    ('angle = "0.1*sin(x)"', "angle", "unknown name 'x' (allowed: t, pi,"),
    ('angle = "0.1*sin(t"', "angle", "syntax error"),
    ('angle = "t.imag"', "angle", "attribute access"),
    ('angle = "0.1*log(t)"', "angle", "is nan at t = 0 s (checked at 10001 times over "
     "[0, time.end = 5 s])"),
    ('angle = "0.1*(t - 2)**-1"', "angle", "at t = 2 s"),
    ('angle = "sqrt(t)"', "angle", '"sqrt(t)": its rate d/dt is inf at t = 0 s'),
    ('angle = "exp(1000*t)"', "angle", "is inf at t = "),
    ('displacement = ["0.1*t", "t", 0]', "displacement", "expected 2 components"),
    ('displacement = ["0.1*t", "1/(t - 1)"]', "displacement", "component 1 \"1/(t - 1)\": "),
    ('angle = 0.2', "angle", "expression needs angle and/or displacement"),
])
def test_motion_expression_errors_name_file_line_and_key(angle, key, says):
    e = error_of(MOTION_BASE.replace("ANGLE", angle))
    assert e.key == f"bodies.0.motion.{key}" and e.line == ANGLE_LINE, str(e)
    assert says in str(e), str(e)


def test_an_override_error_names_the_override():
    e = error_of(BOX, overrides=['blocks.0.velocity=["q", 0]'])
    assert e.file == "--set" and e.key == "blocks.0.velocity" and "unknown name 'q'" in str(e)


# ---- errors through sphcli run: exit 2, nothing written ---------------------------------

@pytest.mark.parametrize("extra,says", [
    ('velocity = ["-100*r", 0]', "blocks.0.velocity: component 0: unknown name 'r'"),
    ('velocity = ["1/floor(x)", 0]', "blocks.0.velocity: component 0 \"1/floor(x)\" is inf"),
    ('velocity = ["x"]', "blocks.0.velocity: expected 2 components"),
    ('pressure = "__import__(\'os\').system(\'touch pwned\')"', "attribute access"),
    ('pressure = "1 +* 2"', "syntax error"),
])
def test_sphcli_run_refuses_bad_expressions_and_writes_nothing(tmp_path, extra, says):
    case = tmp_path / "case.toml"
    case.write_text(BOX + extra + "\n")
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "sphcli.cli", "run", str(case), "-o", str(out),
                           "-q"], capture_output=True, text=True, cwd=tmp_path,
                          timeout=scaled(120))
    assert proc.returncode == 2, proc.stderr
    line = proc.stderr.strip()
    assert line.startswith(f"sphcli: error: {case}:{KEY_LINE}: ") and says in line, line
    assert "Traceback" not in proc.stderr
    assert not out.exists() and not (tmp_path / "pwned").exists()


def test_sphcli_run_refuses_a_motion_expression_that_is_not_finite(tmp_path):
    case = tmp_path / "case.toml"
    case.write_text(MOTION_BASE.replace("ANGLE", 'angle = "1/(t - 1)"'))
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "sphcli.cli", "run", str(case), "-o", str(out),
                           "-q"], capture_output=True, text=True, timeout=scaled(120))
    assert proc.returncode == 2, proc.stderr
    assert f"{case}:{ANGLE_LINE}: bodies.0.motion.angle: \"1/(t - 1)\": is inf at t = 1 s" \
        in proc.stderr
    assert not out.exists()


def test_sphcli_check_json_lists_the_expressions(tmp_path):
    case = tmp_path / "case.toml"
    case.write_text(BOX + 'velocity = ["-10*y", "10*x"]\n')
    proc = subprocess.run([sys.executable, "-m", "sphcli.cli", "check", str(case), "--json"],
                          capture_output=True, text=True, timeout=scaled(120))
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["expressions"] == {"blocks.0.velocity": "[-10*y, 10*x]"}


def test_a_pressure_expression_is_for_fluid_blocks():
    e = error_of(BOX + 'kind = "boundary"\npressure = "1000*(0.3 - y)"\n')
    assert e.key == "blocks.0.pressure" and e.line == KEY_LINE + 1
    assert "for fluid blocks" in e.message


def test_a_pressure_expression_needs_no_gravity():
    """Unlike "hydrostatic", an expression is any field: accepted without gravity."""
    case = load_case_text(BOX + 'pressure = "100"\n')
    _, _, rho = fluid(case)
    assert np.all(rho > 1000.0) and np.ptp(rho) == 0.0


JITTERED = BOX.replace("dx = 0.05\n", "dx = 0.05\njitter = 0.4\n") + \
    'velocity = ["1/floor(abs(x)/0.05 + 0.6)", 0]\n'  # finite on the lattice, not off it


def test_a_jittered_particle_that_meets_a_singularity_stops_the_setup(tmp_path):
    case = load_case_text(JITTERED)  # the loader checks the lattice: finite there
    with pytest.raises(ExpressionError, match=r"^blocks\.0\.velocity: not finite at the "
                       r"particle at x = -?0\.0"):
        initial_state(case)
    path = tmp_path / "case.toml"
    path.write_text(JITTERED)
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "sphcli.cli", "run", str(path), "-o", str(out),
                           "-q"], capture_output=True, text=True, timeout=scaled(120))
    assert proc.returncode == 2, proc.stderr
    assert f"sphcli: error: {path}: blocks.0.velocity: not finite at the particle" in proc.stderr
    assert not out.exists()


def test_angle_and_displacement_are_refused_for_other_kinds():
    e = error_of(SLOSH.replace("period = 1.40", 'period = 1.40\nangle = "0.1*t"'))
    assert e.key == "bodies.0.motion.angle"
    assert 'used by kind = "expression" only, not by "oscillation"' in e.message


def test_an_expression_motion_reproduces_the_oscillation_in_3d():
    """In 3D the angle turns about motion.axis, as the other kinds do."""
    slosh = (REPO / "cases" / "sloshing_rotating_3d.toml").read_text()
    expr = slosh.replace('kind = "oscillation"', 'kind = "expression"').replace(
        "angle_amplitude = 0.1745  # 10 degrees", 'angle = "0.1745*sin(2*pi*t/0.97)"')
    case_a, case_b = load_case_text(slosh), load_case_text(expr)
    per = (False, False, False)
    a = resolve_bodies(case_a, per)[-1].motion
    b = resolve_bodies(case_b, per)[-1].motion
    assert b.kind == "expression" and np.allclose(b.axis, [0.0, 1.0, 0.0])
    for t in np.linspace(0.0, 3.0, 13):
        p, q = MOTIONS["oscillation"].pose(a, t), MOTIONS["expression"].pose(b, t)
        for u, v in ((p.X, q.X), (p.R, q.R), (p.V, q.V), (p.omega, q.omega)):
            np.testing.assert_allclose(v, u, rtol=0, atol=1e-13)


def test_a_run_with_an_expression_motion_is_the_oscillation_run(tmp_path):
    """End to end: the sloshing tank rocked by kind = "expression" with the oscillation's
    sine runs as the shipped oscillation does (the poses agree to 1e-13: the runs agree to
    far below the diagnostics' printed digits)."""
    case = REPO / "cases" / "sloshing_rotating_2d.toml"
    common = ["--set", "time.max_steps=40", "--set", "particles.dx=0.025", "--threads", "1",
              "-q"]
    expr = ["--set", "bodies.0.motion.kind=expression", "--set",
            "bodies.0.motion.angle=0.1396*sin(2*pi*t/1.40)"]
    rows = []
    for name, extra in (("osc", []), ("expr", expr)):
        out = tmp_path / name
        proc = subprocess.run([sys.executable, "-m", "sphcli.cli", "run", str(case), "-o",
                               str(out), *common, *extra], capture_output=True, text=True,
                              timeout=scaled(600))
        assert proc.returncode == 0, proc.stderr
        lines = (out / "diagnostics.csv").read_text().splitlines()
        cols = lines[0].split(",")
        rows.append(np.array([[float(v) for v in r.split(",")] for r in lines[1:]]))
    keep = [cols.index(c) for c in ("time", "kinetic_energy", "momentum_x", "momentum_y",
                                    "max_speed")]
    np.testing.assert_allclose(rows[1][:, keep], rows[0][:, keep], rtol=1e-9, atol=1e-12)
    assert rows[1][-1, cols.index("kinetic_energy")] > 0.0  # the tank set the liquid moving
