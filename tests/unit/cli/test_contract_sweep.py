"""Session 12's sweep of the public contracts on cases nobody tuned for: valid-but-unusual and
bad cases that crashed (traceback, exit 1), ran on silently wrong numbers, or left a record
that lies, each pinned here at the size of a parse or of a run of a few steps."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

import monge.solvers.mass_transport as mt
from monge import driver
from monge.case import guards, load_case
from monge.cli import main
from monge.errors import CaseError

EXAMPLES = Path(__file__).resolve().parents[3] / "examples"
SOD = str(EXAMPLES / "sod_shock_tube.toml")


def _one_line_error(capsys, key: str) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"monge: error: {key}:"), err
    assert "Traceback" not in err[0]
    return err[0]


def _disk(center=(0.0, 0.0), radius=1.0, h=0.2) -> dict:
    return {"problem": "mass-transport", "dim": 2, "name": "disk",
            "domain": {"shape": "disk", "center": list(center), "radius": radius},
            "discretization": {"h": h}, "initial": {"density": "1"},
            "physics": {"diffusivity": 0.01}, "time": {"end": 0.01},
            "output": {"vtk": False, "plot": False}}


# --- guard rails: coordinates the arithmetic cannot carry ----------------------------------

@pytest.mark.parametrize("dim", [1, 2, 3])
def test_the_size_estimate_of_a_huge_ball_is_finite_and_scale_free(dim):
    # was an OverflowError (r**3 of the dict literal, evaluated for every dim) in the guard
    spec = load_case(_disk(radius=1.0, h=0.1) if dim == 2 else {
        **_disk(), "dim": dim, "domain": {"shape": "sphere", "center": [0.0] * dim,
                                          "radius": 1.0},
        "discretization": {"h": 0.1}}).domain
    big = type(spec)(spec.shape, dim, center=spec.center, radius=1e300)
    assert guards.domain_volume(big) == {1: 2e300}.get(dim, math.inf)  # inf, not an error
    # the node count depends on r/h only: the same at (1, 0.1) and (1e300, 1e299)
    assert guards.count_points(big, 1e299) == pytest.approx(guards.count_points(spec, 0.1),
                                                            rel=1e-12)


def test_a_domain_beyond_the_squares_of_floats_is_refused_naming_it(capsys):
    with pytest.raises(CaseError, match=r"^domain: .*beyond 1e\+150"):
        load_case(_disk(radius=1e300, h=1e299))
    with pytest.raises(CaseError, match=r"^domain: "):
        load_case(_disk(center=(0.0, 1e308)))  # was a QhullError (exit 1) in the mesher


def test_an_h_finer_than_the_rounding_of_the_coordinates_is_refused():
    # A disk of radius 1 at x = 1e13 (ulp 2e-3 = 1e-2 h) was meshed to 2 % less area, and
    # the run reported that mass as exact; at 1e10 (ulp 1e-5 h) the area is right to 4e-7.
    with pytest.raises(CaseError, match=r"^discretization\.h: h = 0\.2 is too fine"):
        load_case(_disk(center=(1e13, 0.0)))
    ok = load_case(_disk(center=(1e10, 0.0)))
    assert np.spacing(1e10 + 1.0) <= guards.COORDINATE_ROUNDING * ok.discretization.h


# --- flow: the exact Riemann reference on states it cannot solve ---------------------------

@pytest.mark.parametrize("override, why", [
    ('initial.pressure="where(x < 0.5, 1.0, 0.0)"', "positive density and pressure"),
    ('initial.velocity=["where(x < 0.5, -20, 20)"]', "generate vacuum"),
    ('initial.velocity=["100*sin(x)"]', "generate vacuum"),
])
def test_a_riemann_reference_without_a_star_region_is_a_case_error(capsys, override, why):
    # a pressure of 0 is a valid ideal gas and u_R - u_L > 2 (a_L + a_R)/(gamma - 1) a
    # valid flow (Toro eq. 4.40); the reference's ValueError was a traceback, exit 1
    assert main(["check", SOD, "--set", override]) == 2
    assert why in _one_line_error(capsys, "reference.riemann")


def test_a_riemann_reference_with_a_star_region_is_accepted():
    # Toro's test 2 ("123"): u_R - u_L = 4 < 2 (a_L + a_R)/(gamma - 1) = 7.48
    case = load_case(SOD, ['initial.velocity=["where(x < 0.5, -2, 2)"]',
                           'initial.density="1"', 'initial.pressure="0.4"'])
    assert case.reference is not None


# --- dislocations: a loop that the first remeshing removes ---------------------------------

def _loops(radius, **transport) -> dict:
    return {"problem": "dislocations",
            "material": {"shear_modulus": 1.0, "poisson_ratio": 0.3, "core_radius": 1.0,
                         "drag": 1.0},
            "loops": [{"kind": "glide", "radius": radius, "normal": [0, 0, 1],
                       "burgers": [1, 0, 0], "monopoles": 64}],
            "transport": transport, "time": {"end": 10.0, "dt": 5.0}}


def test_a_loop_below_the_collapse_radius_is_refused_naming_its_radius():
    # it was removed at step 1 and step 2 crashed on the empty configuration (exit 1)
    with pytest.raises(CaseError, match=r"^loops\.0\.radius: .*collapse_radius = 2"):
        load_case(_loops(0.5))
    assert load_case(_loops(0.5, collapse_radius=0.4)).loops[0].radius == 0.5
    assert load_case({**_loops(0.5), "time": {"end": 0}}).time.end == 0  # the energy only
    assert load_case(_loops(0.5, remesh=False)).transport.remesh is False


def test_a_case_that_names_no_scheme_runs_line_free_with_its_remeshing_filters():
    # issue 18: the seeds' line-free scheme is the default; each scheme's own defaults follow
    tr = load_case(_loops(10.0)).transport
    assert (tr.scheme, tr.shape, tr.reconnect, tr.resync, tr.smooth) == (
        "line-free", "gaussian", True, 1.0, 1.0)
    tr = load_case(_loops(10.0, scheme="line-based")).transport
    assert (tr.scheme, tr.shape, tr.reconnect, tr.resync, tr.smooth) == (
        "line-based", "lme", False, 0.0, 0.0)
    with pytest.raises(CaseError, match=r"^transport\.resync: is for transport\.scheme"):
        load_case(_loops(10.0, scheme="line-based", resync=0.5))


def test_node_spacing_zero_names_the_support_only_where_the_scheme_uses_it():
    # node_spacing = 0 (every monopole a node) was refused as "transport.support: must be
    # > 0", a key not in the case, even by the line-based scheme, which has no support
    case = load_case(_loops(10.0, node_spacing=0, scheme="line-based"))
    assert case.transport.node_spacing == 0 and case.transport.support > 0
    with pytest.raises(CaseError, match=r"^transport\.support: missing: its default"):
        load_case(_loops(10.0, node_spacing=0))  # the default scheme, line-free
    assert load_case(_loops(10.0, node_spacing=0, scheme="line-free",
                            support=2.5)).transport.support == 2.5


# --- the record of a run ---------------------------------------------------------------------

def _line(**time) -> dict:
    return {"problem": "mass-transport", "dim": 1, "name": "line",
            "domain": {"shape": "box", "lower": [-1], "upper": [1]},
            "discretization": {"h": 0.1}, "initial": {"density": "1 + exp(-x**2/0.02)"},
            "physics": {"diffusivity": 0.01}, "time": {"end": 0.05, **time},
            "output": {"every": 1, "plot": False}}


def test_a_run_that_fails_on_a_bug_records_failed_and_keeps_its_snapshots(tmp_path,
                                                                         monkeypatch):
    step = mt.step
    calls = []

    def broken(model, state, dt):
        calls.append(1)
        if len(calls) == 2:
            raise ZeroDivisionError("a bug")
        return step(model, state, dt)

    monkeypatch.setattr(mt, "step", broken)
    with pytest.raises(ZeroDivisionError):
        driver.run(_line(dt=0.01), out=tmp_path)
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["status"] == "failed" and s["error"] == "ZeroDivisionError: a bug"  # was "running"
    assert s["steps"] == 1 and [f for f in s["snapshots"]] == ["line_0.vtu", "line_1.vtu"]
    assert all((tmp_path / f).is_file() for f in s["snapshots"])


def test_a_free_particles_restart_refuses_a_new_time_end_by_name(tmp_path, capsys):
    case = {"problem": "free-particles", "dim": 1, "name": "fp",
            "source": {"density": "exp(-x**2/2)",
                       "domain": {"shape": "box", "lower": [-6], "upper": [6]}},
            "target": {"density": "exp(-(x - 1)**2/2)"},
            "discretization": {"particles": 32, "steps": 2}, "time": {"end": 1.0},
            "output": {"vtk": False, "plot": False}}
    driver.run(case, out=tmp_path)
    # time.end is T, the duration of the path: the solver refused it as "another machine or
    # library version?"; output.* may still change
    with pytest.raises(CaseError, match=r"^--restart: .* in time\.end .*duration T"):
        driver.run(case, out=tmp_path, overrides=["time.end=2"], restart=True)
    s = driver.run(case, out=tmp_path, overrides=["output.every=2"], restart=True)
    assert s["status"] == "completed" and s["restarted_from"]["step"] == 2


# --- flow: a solid given an initial pressure it cannot take ---------------------------------

@pytest.mark.parametrize("example", ["elastic_bar_wave.toml", "taylor_anvil.toml"])
def test_an_initial_pressure_on_a_solid_without_an_eos_is_a_case_error(capsys, example):
    # neo-Hookean, and j2 with a bulk modulus: init_state's ValueError was a traceback, exit 1
    assert main(["check", str(EXAMPLES / example),
                 "--set", 'bodies.0.initial.pressure="1e5"']) == 2
    assert "stress-free" in _one_line_error(capsys, "bodies.0.initial.pressure")


def test_an_initial_pressure_on_a_solid_with_an_eos_is_accepted():
    case = load_case(EXAMPLES / "hypervelocity_impact.toml",
                     ['bodies.0.initial.pressure="1e5"'])
    assert case.bodies[0].material.eos is not None and case.bodies[0].initial.pressure


# --- convergence of a family without h -------------------------------------------------------

@pytest.mark.parametrize("example", ["shrinking_circle.toml", "field_lines_abc.toml",
                                     "free_particles_gaussians.toml"])
def test_convergence_of_a_family_without_h_is_refused_by_name(tmp_path, capsys, example):
    # surfaces and field lines: AttributeError 'discretization' (traceback, exit 1)
    assert main(["convergence", str(EXAMPLES / example), "--levels", "2",
                 "--out", str(tmp_path), "--quiet"]) == 2
    assert "no node spacing h" in _one_line_error(capsys, "discretization.h")
    assert not any(tmp_path.iterdir())  # refused before any run


def test_a_restart_to_an_end_before_the_checkpoint_is_refused_and_keeps_the_record(tmp_path):
    driver.run(_line(dt=0.01), out=tmp_path, overrides=["time.end=0.1", "output.every=5"])
    before = (tmp_path / "summary.json").read_text()
    # it "completed" at t = 0.1 with time.end = 0.05 in its record, no step taken
    with pytest.raises(CaseError, match=r"^time\.end: 0\.05 is before the checkpoint's time"):
        driver.run(_line(dt=0.01), out=tmp_path, overrides=["output.every=5"], restart=True)
    assert (tmp_path / "summary.json").read_text() == before
    s = driver.run(_line(dt=0.01), out=tmp_path, overrides=["time.end=0.12", "output.every=5"],
                   restart=True)
    assert s["status"] == "completed" and s["steps"] == 12 and s["time"] == pytest.approx(0.12)


def test_a_mesh_key_naming_a_folder_says_so(capsys):
    assert main(["check", str(EXAMPLES / "diffusion_l_bracket.toml"),
                 "--set", 'domain.mesh="meshes"']) == 2  # was "does not exist"
    assert "'meshes' is a folder, not a mesh file" in _one_line_error(capsys, "domain.mesh")


def test_a_field_lines_max_spacing_below_the_target_is_refused(tmp_path):
    # it ran, re-spacing every closed line at every step back to the (larger) target
    with pytest.raises(CaseError, match=r"^transport\.max_spacing: must exceed the spacing"):
        driver.run(EXAMPLES / "field_lines_abc.toml", out=tmp_path,
                   overrides=["transport.max_spacing=1e-9", "output.vtk=false",
                              "output.plot=false"])
    assert json.loads((tmp_path / "summary.json").read_text())["status"] == "failed"


# --- surfaces: a geometry of more particles than a run can set up --------------------------

def test_a_grain_network_of_too_many_particles_is_refused_before_any_work():
    # spacing 1e-9 (2e10 particles) was still in init after 10 minutes, at 3.6 GB
    with pytest.raises(CaseError, match=r"^geometry\.spacing: 1e-09 puts about 2e\+10"):
        load_case(EXAMPLES / "grain_network_2d.toml", ["geometry.spacing=1e-9"])
    with pytest.raises(CaseError, match=r"^geometry\.particles: must be <= 1000000"):
        load_case(EXAMPLES / "shrinking_circle.toml", ["geometry.particles=100000000"])
    assert load_case(EXAMPLES / "grain_network_2d.toml").geometry.spacing == 0.02


# --- output paths of the other subcommands ------------------------------------------------------

def test_verify_into_a_file_is_a_one_line_error(tmp_path, capsys):
    f = tmp_path / "afile"
    f.write_text("x")
    # was a FileExistsError traceback from verify's mkdir, exit 1
    assert main(["verify", "--only", "heat-kernel-1d", "--out", str(f)]) == 2
    assert "is a file, not a folder" in _one_line_error(capsys, "--out")
    assert f.read_text() == "x"


def test_render_into_a_folder_is_refused_before_rendering(tmp_path, capsys):
    # with a 3D run, os.replace(tmp, folder) was an IsADirectoryError traceback after the
    # rendering; the picture's path is now checked first (here before the run folder)
    assert main(["render", str(tmp_path / "no_run"), "--out", str(tmp_path)]) == 2
    assert "is a folder" in _one_line_error(capsys, "--out")


# --- lines and surfaces: coordinates beyond what their geometry can carry ----------------------

@pytest.mark.parametrize("example, override, key", [
    # a segfault (field lines' cell list of non-finite size), a ValueError (NaN monopoles)
    ("field_lines_abc.toml", "lines.0.center=[1e300, 0, 0]", "lines.0"),
    ("glide_loop_expansion.toml", "loops.0.center=[1e300, 0, 0]", "loops.0"),
    ("shrinking_circle.toml", "geometry.center=[1e300, 0]", "geometry"),
    # minutes on coinciding monopoles (ulp 16384 against a spacing of 1)
    ("glide_loop_expansion.toml", "loops.0.center=[1e20, 0, 0]", "loops.0.center"),
    ("field_lines_abc.toml", "lines.0.center=[1e20, 0, 0]", "lines.0"),
    ("shrinking_circle.toml", "geometry.center=[1e20, 0]", "geometry.center"),
])
def test_line_and_surface_coordinates_the_arithmetic_cannot_carry_are_refused(
        capsys, example, override, key):
    assert main(["check", str(EXAMPLES / example), "--set", override]) == 2
    msg = _one_line_error(capsys, key)
    assert "beyond 1e+150" in msg or "too fine for coordinates" in msg


def test_line_coordinates_far_from_the_origin_but_resolved_are_accepted():
    case = load_case(EXAMPLES / "glide_loop_expansion.toml", ["loops.0.center=[1e8, 0, 0]"])
    assert case.loops[0].center == (1e8, 0.0, 0.0)
