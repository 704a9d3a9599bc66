"""The C export (``flatmpc codegen``): the generated project builds without a warning, its
own unit test and benchmark run, it allocates nothing, and the compiled controller flown
through the simulator equals the Python controller (paper case, 5 m/s from the east), with
either QP solver: OSQP's generated code, or DAQP's sources on the condensed QP."""

from __future__ import annotations

import dataclasses
import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from flatmpc.cli import main
from flatmpc.codegen import CompiledController, build, generate
from flatmpc.codegen.build import toolchain
from flatmpc.errors import CodegenError, ScenarioError
from flatmpc.planning.planner import plan
from flatmpc.sim.runner import run_case
from flatmpc.formats.scenario_file import load_scenario
from flatmpc.settings.wind import parse_wind
from tests._model import on_3dof

MISSING = toolchain()
needs_cc = pytest.mark.skipif(MISSING is not None, reason=f"no C toolchain: {MISSING}")

#: The metrics compared between the C and the Python controller [m].
COMPARED = ("path_error_rms_m", "path_error_max_m", "tracking_error_rms_m",
            "max_waypoint_miss_m")


def fly_python_and_c(sc, tr, mode, project):
    """The flight of ``sc`` in ``mode`` by the Python controller and by the compiled one of
    ``project``: ``(res_py, m_py, res_c, m_c)``."""
    res_py, m_py = run_case(sc, tr, mode)
    res_c, m_c = run_case(sc, tr, mode,
                          controller_factory=lambda s, t: CompiledController(project, t))
    return res_py, m_py, res_c, m_c


def unit_test_output(project):
    """The output of ``project``'s own unit test (``flatmpc_test``), which must pass."""
    r = subprocess.run([str(Path(project) / "build" / "flatmpc_test")], capture_output=True,
                       text=True)
    assert r.returncode == 0 and "FAIL" not in r.stdout, r.stdout
    return r.stdout


def with_solver(sc, solver):
    return sc.with_(controller=dataclasses.replace(sc.controller, qp_solver=solver))


@pytest.fixture(scope="module")
def case():
    """The paper case in 5 m/s from the east, with OSQP (the tests of DAQP's export ask for
    it by name)."""
    sc = load_scenario("paper")
    sc = sc.with_(simulation=dataclasses.replace(sc.simulation, wind=parse_wind("5@90")))
    tr = plan(sc.mission, sc.limits, sc.planner).trajectory
    return with_solver(sc, "osqp"), tr


@pytest.fixture(scope="module")
def projects(case, tmp_path_factory):
    if MISSING is not None:
        pytest.skip(f"no C toolchain: {MISSING}")
    sc, tr = case
    out = {}
    for mode in ("tracking", "path"):
        d = tmp_path_factory.mktemp(f"c-{mode}")
        generate(sc, tr, mode, d, force=True)
        build(d)
        out[mode] = d
    return out


@pytest.fixture(scope="module")
def daqp_projects(case, tmp_path_factory):
    if MISSING is not None:
        pytest.skip(f"no C toolchain: {MISSING}")
    sc, tr = case
    out = {}
    for mode in ("tracking", "path"):
        d = tmp_path_factory.mktemp(f"c-daqp-{mode}")
        generate(with_solver(sc, "daqp"), tr, mode, d, force=True)
        build(d)
        out[mode] = d
    return out


def max_position_difference(res_a, res_b):
    """The largest horizontal distance between two flights, step by step [m], and the
    number of steps compared (the flights may end a step apart)."""
    n = min(res_a.steps, res_b.steps)
    return float(np.max(np.hypot(*(res_a.y[:n, :2] - res_b.y[:n, :2]).T))), n


@needs_cc
@pytest.mark.slow
@pytest.mark.parametrize("mode", ["tracking", "path"])
def test_compiled_daqp_controller_flies_the_python_flight(case, daqp_projects, mode):
    """DAQP is exact: the C and the Python controller solve the same condensed QP to the
    same active set, so the flights agree to rounding over the whole flight."""
    sc, tr = case
    res_py, m_py, res_c, m_c = fly_python_and_c(with_solver(sc, "daqp"), tr, mode,
                                                daqp_projects[mode])
    assert m_c.completed and m_py.completed and m_c.solver_failures == 0
    d, n = max_position_difference(res_py, res_c)
    assert n > 10000 and d <= 1e-6
    assert np.max(np.abs(res_py.u[:n] - res_c.u[:n])) < 1e-9


@needs_cc
def test_daqp_project_has_daqp_sources_no_heap_and_its_unit_test_passes(daqp_projects):
    d = daqp_projects["path"]
    m = json.loads((d / "manifest.json").read_text())
    from flatmpc.codegen.daqp_source import installed_version

    assert m["qp_solver"] == "daqp" and m["daqp"] == installed_version()
    assert "osqp" not in m and not (d / "osqp").exists()
    for f in ("daqp/src/daqp.c", "daqp/include/api.h", "daqp/fmpc_daqp.c",
              "daqp/fmpc_daqp_heap.h", "src/flatmpc_qp_daqp.c", "src/flatmpc_qp.h"):
        assert (d / f).is_file(), f
    out = unit_test_output(d)
    assert "ok   no memory taken after init" in out
    log = (d / "build" / "build.log").read_text()
    assert not [ln for ln in log.splitlines() if "warning" in ln and "flatmpc_" in ln]
    if shutil.which("nm") is not None:
        lib = d / "build" / "libflatmpc_controller.so"
        r = subprocess.run(["nm", "-D", "--undefined-only", str(lib)], capture_output=True,
                           text=True)
        imports = {ln.split()[-1].split("@")[0] for ln in r.stdout.splitlines() if ln.strip()}
        assert "cos" in imports
        assert not imports & {"malloc", "calloc", "realloc", "free", "aligned_alloc"}
    r = subprocess.run([str(d / "build" / "flatmpc_bench"), "1"], capture_output=True, text=True)
    assert r.returncode == 0 and " 0 failed solves" in r.stdout


@needs_cc
@pytest.mark.slow
@pytest.mark.parametrize("mode", ["tracking", "path"])
def test_compiled_controller_equals_python(case, projects, mode):
    sc, tr = case
    res_py, m_py, res_c, m_c = fly_python_and_c(sc, tr, mode, projects[mode])
    assert m_c.completed and m_py.completed
    for k in COMPARED:
        assert abs(getattr(m_c, k) - getattr(m_py, k)) <= 1e-4, k
    n = min(res_py.u.shape[0], res_c.u.shape[0])
    assert n > 10000
    assert np.max(np.abs(res_py.u[:n] - res_c.u[:n])) < 1e-4      # the commands, step by step
    assert m_c.solver_failures == 0


@needs_cc
@pytest.mark.slow
def test_compiled_controller_equals_python_on_6dof_in_turbulence(case, tmp_path):
    """The turn-gain map (k != 1), the lead of the identified response delay, the gust in
    the model, the path-frame weights and the capture, on the 6-DOF plant in 8 m/s and
    moderate turbulence.

    With OSQP's termination test every iteration. The commands agree to rounding
    (1e-12 at the first steps), and turbulence amplifies it: here they agreed to 1e-8
    for the first 51 s and to 1e-4 for 58 s (the ~220 steps that stop at the iteration
    limit apply an iterate that rounding moves), and the path error rms of the whole
    flight to 0.3 %. With the default test every 10 iterations rounding moves where
    the test stops in a few steps (the docs, "The exported C controller")."""
    sc, tr = case
    sc = sc.with_(simulation=dataclasses.replace(sc.simulation, plant="6dof", wind=parse_wind("8@45"),
                                                 gusts="moderate", seed=3),
                  controller=dataclasses.replace(sc.controller, osqp_check_termination=1))
    proj = generate(sc, tr, "path", tmp_path / "p6")
    assert proj.manifest["turn_gain"] != 1.0
    assert proj.manifest["response_delay_s"] == pytest.approx(0.2)
    assert proj.manifest["gust_lag_s"] == pytest.approx(0.3)
    build(proj.path)
    # its own unit test passes: the test plant turns with the lead's delay (before, every
    # 6-DOF project failed it, measuring 12 m to the led reference point)
    unit_test_output(proj.path)
    res_py, m_py, res_c, m_c = fly_python_and_c(sc, tr, "path", proj.path)
    assert m_py.path_error_rms_m > 1.0              # a real disturbance, not the nominal case
    n = min(res_py.steps, res_c.steps)           # the flights may end a step apart
    early = res_py.t[:n] < 40.0
    assert early.sum() > 3000
    assert np.max(np.abs(res_py.u[:n][early] - res_c.u[:n][early])) < 1e-6
    assert m_c.completed and m_py.completed
    assert m_c.path_error_rms_m == pytest.approx(m_py.path_error_rms_m, rel=0.02)
    assert m_c.max_waypoint_miss_m == pytest.approx(m_py.max_waypoint_miss_m, rel=0.05)


@needs_cc
def test_build_has_no_warning_in_our_code(projects):
    for d in projects.values():
        log = (d / "build" / "build.log").read_text()
        ours = [ln for ln in log.splitlines() if "warning" in ln
                and re.search(r"(src|bench|test|include)/flatmpc_", ln)]
        assert ours == []
        assert "-Wall -Wextra" in (d / "CMakeLists.txt").read_text()


@needs_cc
def test_unit_test_and_benchmark_run(projects):
    d = projects["path"]
    assert unit_test_output(d).count("ok") >= 7
    r = subprocess.run([str(d / "build" / "flatmpc_bench"), "1"], capture_output=True, text=True)
    assert r.returncode == 0
    med = float(re.search(r"^median ([0-9.]+) us$", r.stdout, re.M).group(1))
    p99 = float(re.search(r"^p99 ([0-9.]+) us$", r.stdout, re.M).group(1))
    rms = float(re.search(r"rms ([0-9.]+) m", r.stdout).group(1))
    assert 0 < med <= p99
    assert rms < 0.05                        # the C flight follows the path (3-DOF, 5 m/s)
    assert " 0 failed solves" in r.stdout


@needs_cc
@pytest.mark.skipif(shutil.which("nm") is None, reason="no nm to list the library's imports")
def test_library_allocates_nothing(projects):
    lib = projects["path"] / "build" / "libflatmpc_controller.so"
    r = subprocess.run(["nm", "-D", "--undefined-only", str(lib)], capture_output=True, text=True)
    imports = {ln.split()[-1].split("@")[0] for ln in r.stdout.splitlines() if ln.strip()}
    assert "cos" in imports                  # the listing works
    assert not imports & {"malloc", "calloc", "realloc", "free", "aligned_alloc"}


@needs_cc
def test_compiled_controller_refuses_another_reference(projects):
    sc = load_scenario(str(Path(__file__).parents[1] / "scenarios" / "climb.toml"))
    other = plan(sc.mission, sc.limits, sc.planner).trajectory
    with pytest.raises(CodegenError, match="another reference"):
        CompiledController(projects["path"], other)


@needs_cc
@pytest.mark.slow
def test_cli_simulate_with_controller(projects, capsys):
    d = projects["path"]
    assert main(["simulate", "paper", "--wind", "5@90", "--controller", str(d), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["mode"] == "path" and out["controller"]["compiled"] == str(d)
    assert out["completed"] and out["path_error_rms_m"] < 0.01
    assert main(["simulate", "paper", "--controller", str(d), "--mode", "tracking"]) == 2
    assert "compiled 'path' controller" in capsys.readouterr().err
    # made for the 3-DOF plant (k = 1, no delay), flown on the 6-DOF one: both are named
    assert main(["simulate", "paper", "--plant", "6dof", "--controller", str(d), "--json"]) == 0
    err = capsys.readouterr().err
    assert "turn gain 1; for this flight's plant it is 0.943" in err
    assert "response delay 0; for this flight's plant and sensors it is 0.2" in err
    assert "gust lag 0; for this flight's plant it is 0.3" in err
    assert "gust filter" not in err
    # made without sensor noise, flown with 5 cm of it: the gust filter is named
    assert main(["simulate", "paper", "--noise", "0.05,0.05,0.001,0.05,0.02,0.0005",
                 "--controller", str(d), "--json"]) == 0
    err = capsys.readouterr().err
    assert re.search(r"gust filter 0.05; for this flight's sensors it is 0\.09[5-9]", err), err
    assert "turn gain" not in err


@needs_cc
@pytest.mark.slow
def test_compiled_daqp_controller_flies_the_python_flight_on_6dof_in_turbulence(case, tmp_path):
    """The turn-gain map, the lead, the gust model, the path-frame weights and the capture
    on the 6-DOF plant in 8 m/s from 45° and moderate turbulence: with DAQP the whole
    flight agrees to 1e-6 m (OSQP's stops at a tolerance amplify rounding, above)."""
    sc, tr = case
    sc = with_solver(sc, "daqp").with_(simulation=dataclasses.replace(
        sc.simulation, plant="6dof", wind=parse_wind("8@45"), gusts="moderate", seed=3))
    proj = generate(sc, tr, "path", tmp_path / "p6")
    build(proj.path)
    res_py, m_py, res_c, m_c = fly_python_and_c(sc, tr, "path", proj.path)
    assert m_py.path_error_rms_m > 1.0              # a real disturbance, not the nominal case
    assert m_c.completed and m_py.completed
    d, n = max_position_difference(res_py, res_c)
    assert n > 15000 and d <= 1e-6


@needs_cc
@pytest.mark.slow
@pytest.mark.parametrize("solver", ["osqp", "daqp"])
def test_compiled_speed_linear_equals_python(case, tmp_path, solver):
    """``speed-linear``: α as the QP's third input (its column B2 = dt f at the cell's
    point, its box, (8.34) in the clock), with a lead and a turn gain k != 1 so that α
    also scales the lead's virtual time and the bank map is on."""
    sc, tr = case
    sc = with_solver(sc, solver)
    sc = sc.with_(controller=dataclasses.replace(sc.controller, turn_gain=0.95,
                                                 response_delay_s=0.2, gust_lag_s=0.1))
    proj = generate(sc, tr, "speed-linear", tmp_path / "sl")
    assert proj.manifest["mode"] == "speed-linear"
    assert proj.manifest["qp"]["variables"] == sc.controller.horizon * 6     # 3 states, 3 inputs
    build(proj.path)
    unit_test_output(proj.path)
    res_py, m_py, res_c, m_c = fly_python_and_c(sc, tr, "speed-linear", proj.path)
    assert m_c.completed and m_py.completed and m_c.solver_failures == 0
    n = min(res_py.u.shape[0], res_c.u.shape[0])
    assert n > 10000
    assert np.nanstd(res_py.alpha[:n]) > 1e-4                    # α moves: it is planned
    assert np.max(np.abs(res_py.alpha[:n] - res_c.alpha[:n])) < 1e-6
    assert np.max(np.abs(res_py.u[:n] - res_c.u[:n])) < 1e-6      # the commands, step by step
    for k in COMPARED:
        assert abs(getattr(m_c, k) - getattr(m_py, k)) <= 1e-4, k


def test_generate_refuses_what_it_cannot_export(case, tmp_path):
    sc, tr = case
    with pytest.raises(ScenarioError, match="--mode: the C export supports tracking, path"):
        generate(sc, tr, "speed", tmp_path / "a")
    ah = sc.with_(controller=dataclasses.replace(sc.controller, adaptive_horizon=True))
    with pytest.raises(ScenarioError, match="controller.adaptive_horizon: the C export of "
                                            "speed-linear flies the fixed horizon only"):
        generate(ah, tr, "speed-linear", tmp_path / "h")
    tv = sc.with_(controller=dataclasses.replace(sc.controller, model="time-varying"))
    with pytest.raises(ScenarioError, match="controller.model: the C export supports 'single'"):
        generate(tv, tr, "path", tmp_path / "b")
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "keep.txt").write_text("x")
    with pytest.raises(ScenarioError, match="exists and is not empty"):
        generate(sc, tr, "path", tmp_path / "c")
    with pytest.raises(CodegenError, match="not a project written by `flatmpc codegen`"):
        CompiledController(tmp_path / "c")


def test_generated_files(case, tmp_path):
    sc, tr = case
    proj = generate(sc, tr, "tracking", tmp_path / "p")
    for f in ("CMakeLists.txt", "manifest.json", "src/flatmpc_controller.c", "src/flatmpc_data.c",
              "src/flatmpc_data.h", "include/flatmpc_controller.h", "bench/flatmpc_bench.c",
              "test/flatmpc_test.c", "osqp/fmpc_workspace.c", "osqp/osqp_configure.h"):
        assert (proj.path / f).is_file(), f
    assert "#define OSQP_EMBEDDED_MODE 2" in (proj.path / "osqp" / "osqp_configure.h").read_text()
    m = json.loads((proj.path / "manifest.json").read_text())
    assert m["mode"] == "tracking" and m["horizon"] == sc.controller.horizon
    data = (proj.path / "src" / "flatmpc_data.h").read_text()
    assert f"#define FMPC_SPL_NT {tr.spline.t.size}" in data


def test_osqp_settings_reach_osqp_and_the_export(case, tmp_path):
    from flatmpc.control.mpc import PathMPC

    sc, tr = case
    st = PathMPC(tr, sc.limits, on_3dof(sc.controller)).mpc._settings
    assert (st["check_termination"], st["max_iter"]) == (10, 150)
    c1 = dataclasses.replace(sc.controller, osqp_check_termination=1, osqp_max_iter=80)
    st = PathMPC(tr, sc.limits, on_3dof(c1)).mpc._settings
    assert (st["check_termination"], st["max_iter"]) == (1, 80)
    proj = generate(sc.with_(controller=c1), tr, "path", tmp_path / "p")
    assert proj.manifest["osqp_check_termination"] == 1
    assert proj.manifest["osqp_max_iter"] == 80
    with pytest.raises(ScenarioError, match="osqp_check_termination: expected an integer >= 1"):
        dataclasses.replace(sc.controller, osqp_check_termination=0)


def test_manifest_mismatches_name_what_differs_from_the_flight(case):
    from flatmpc.codegen import manifest_mismatches
    from flatmpc.control.identify import identify

    sc, tr = case
    ident = identify(sc, tr).controller
    made = {"turn_gain": ident.turn_gain, "response_delay_s": ident.response_delay_s,
            "gust_lag_s": ident.gust_lag_s, "gust_filter_s": ident.gust_filter_s}
    assert made["turn_gain"] == 1.0 and made["gust_lag_s"] == 0.0   # the 3-DOF plant's
    assert manifest_mismatches(made, sc, tr) == []
    lines = manifest_mismatches({**made, "turn_gain": 0.943, "gust_lag_s": 0.3}, sc, tr, "P")
    assert lines == ["P was generated with the turn gain 0.943; for this flight's plant it is 1 "
                     "(generate it for the 3dof plant and these sensors)",
                     "P was generated with the gust lag 0.3; for this flight's plant it is 0 "
                     "(generate it for the 3dof plant and these sensors)"]


def test_the_codegen_command_writes_a_project_identified_on_the_plant_asked(tmp_path, capsys):
    # the command shares simulate's options (--plant, --aircraft, --wind): a default run
    # and one identified on the 6-DOF plant both write their project and manifest
    for extra, name in (([], "p3"), (["--plant", "6dof"], "p6")):
        assert main(["codegen", "--mode", "tracking", "--out", str(tmp_path / name), "--json",
                     *extra]) == 0
        m = json.loads(capsys.readouterr().out)
        assert m["mode"] == "tracking" and Path(m["path"]).is_dir()


def _fake_daqp_sdist(path, version):
    import io
    import tarfile

    with tarfile.open(path, "w:gz") as tf:
        for name, text in ((f"daqp-{version}/PKG-INFO", f"Name: daqp\nVersion: {version}\n"),
                           (f"daqp-{version}/csrc/src/daqp.c", "int x;\n"),
                           (f"daqp-{version}/csrc/include/api.h", "\n")):
            data = text.encode()
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tf.addfile(info, io.BytesIO(data))
    return path


def test_daqp_sources_of_another_version_or_missing_are_refused_by_name(case, tmp_path,
                                                                        monkeypatch, capsys):
    from flatmpc.codegen.daqp_source import ENV_VAR, daqp_csrc, installed_version

    sc, tr = case
    old = _fake_daqp_sdist(tmp_path / "daqp-0.0.1.tar.gz", "0.0.1")
    with pytest.raises(CodegenError, match=r"--daqp-source: DAQP 0\.0\.1 in .*, but the "
                                           r"installed daqp is"):
        daqp_csrc(old)
    with pytest.raises(CodegenError, match="--daqp-source: .* does not exist"):
        daqp_csrc(tmp_path / "nowhere.tar.gz")
    monkeypatch.setenv(ENV_VAR, str(old))
    with pytest.raises(CodegenError, match=f"{ENV_VAR}: DAQP 0.0.1"):
        daqp_csrc()
    monkeypatch.delenv(ENV_VAR)
    same = _fake_daqp_sdist(tmp_path / "same.tar.gz", installed_version())
    csrc, version = daqp_csrc(same)
    assert version == installed_version() and (csrc / "src" / "daqp.c").is_file()
    # the command names the option
    assert main(["codegen", "--mode", "path", "--qp-solver", "daqp", "--out",
                 str(tmp_path / "p"), "--daqp-source", str(old)]) == 2
    assert "--daqp-source: DAQP 0.0.1" in capsys.readouterr().err
