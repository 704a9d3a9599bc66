"""Write a self-contained C project of the ``tracking``, ``path`` or ``speed-linear``
controller of a scenario.

The generator reads the one problem description every MPC mode shares
(:class:`~flatmpc.control.mpc.horizon.Problem`, built by the mode's Python controller) and writes:

``flatmpc_data.h``, ``flatmpc_data.c``
    The scenario's numbers: the reference's B-spline (knots and coefficients; C evaluates
    it and its derivatives by de Boor), the grids' steps, the linearization points' times,
    limits, weights, the wind estimator's, the clock's and the capture's settings, and the
    QP's structure (where the model, terminal and vector entries sit in OSQP's form of
    the QP, and for DAQP where the condensation takes them).
``src/flatmpc_controller.c``, ``include/flatmpc_controller.h``
    The controller, the same C file for every scenario (:mod:`flatmpc.codegen` has its
    parts), and the QP behind one interface (``src/flatmpc_qp.h``) with the scenario's
    ``controller.qp_solver``:
``src/flatmpc_qp_daqp.c``, ``daqp/``
    DAQP on the QP condensed to its inputs, as
    :class:`~flatmpc.control.mpc.condensed.CondensedQP` does in Python; DAQP's C sources
    from the installed package's source distribution
    (:func:`~flatmpc.codegen.daqp_source.daqp_csrc`), its allocations at set-up on a static
    arena sized here (no heap).
``src/flatmpc_qp_osqp.c``, ``osqp/``
    The QP through OSQP's own code generation (``OSQP.codegen``, matrix updates: embedded
    mode 2), set up once in Python exactly as the Python controller sets it up.
``bench/flatmpc_bench.c``, ``test/flatmpc_test.c``, ``CMakeLists.txt``
    A benchmark that flies the reference on the 3-DOF model in C and prints the step's
    median and p99, a unit test (CTest), and the build: a static library, a shared one
    (for :class:`~flatmpc.codegen.CompiledController`), both programs.
``manifest.json``
    What was generated: mode, scenario, reference, sizes, the QP solver, flatmpc's and
    the solver's versions.

Which controllers export: ``tracking``, ``path`` and ``speed-linear`` with the default
problem (wind-aware, wind-feasibly timed reference; RK4 models expanded about the
reference; one Voronoi cell per horizon; Riccati or zero terminal cost; a fixed
turn-rate gain; for ``speed-linear`` α as the QP's third input with its column in the
Taylor form, on the fixed horizon). Anything else is refused with a
:class:`~flatmpc.errors.ScenarioError` that names the setting.
"""

from __future__ import annotations

import hashlib
import json
import math
import shutil
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from flatmpc.errors import ScenarioError
from flatmpc.settings.scenario import Scenario
from flatmpc.planning.trajectory import Trajectory

if TYPE_CHECKING:
    from flatmpc.sim.plant import Plant

__all__ = ["EXPORTABLE_MODES", "GeneratedProject", "generate", "trajectory_digest"]

#: Modes the generator exports.
EXPORTABLE_MODES = ("tracking", "path", "speed-linear")

_TEMPLATES = ("flatmpc_controller.c", "flatmpc_controller.h", "flatmpc_bench.c",
              "flatmpc_test.c", "flatmpc_qp.h")


@dataclass(frozen=True)
class GeneratedProject:
    """What :func:`generate` wrote.

    Attributes
    ----------
    path : Path
        The project's directory.
    mode : str
    manifest : dict
        The contents of ``manifest.json``.
    """

    path: Path
    mode: str
    manifest: dict[str, Any]


def trajectory_digest(trajectory: Trajectory) -> str:
    """A short hash of a reference's spline (knots, coefficients, degree)."""
    sp = trajectory.spline
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(sp.t, float).tobytes())
    h.update(np.ascontiguousarray(sp.c, float).tobytes())
    h.update(str(int(sp.k)).encode())
    return h.hexdigest()[:16]


def _check_supported(scenario: Scenario, mode: str) -> None:
    if mode not in EXPORTABLE_MODES:
        raise ScenarioError(f"--mode: the C export supports {', '.join(EXPORTABLE_MODES)}, "
                            f"got {mode!r}")
    c = scenario.controller
    need = {"timing": "wind-feasible", "wind_reference": True, "model": "single",
            "affine": "reference", "discretization": "rk4", "reference_input": "linear",
            "rate_penalty": "deviation"}
    for field, want in need.items():
        got = getattr(c, field)
        if got != want:
            raise ScenarioError(f"controller.{field}: the C export supports {want!r} only, "
                                f"got {got!r}")
    if c.terminal not in ("riccati", "none"):
        raise ScenarioError(f"controller.terminal: the C export supports 'riccati' or 'none', "
                            f"got {c.terminal!r}")
    if isinstance(c.turn_gain, str):
        raise ScenarioError(f"controller.turn_gain: the C export needs a fixed gain (a number, "
                            f"or 'identify' resolved first), got {c.turn_gain!r}")
    if isinstance(c.response_delay_s, str):
        raise ScenarioError(f"controller.response_delay_s: the C export needs a fixed delay (a "
                            f"number, or 'identify' resolved first), got {c.response_delay_s!r}")
    if isinstance(c.gust_lag_s, str):
        raise ScenarioError(f"controller.gust_lag_s: the C export needs a fixed lag (a number, "
                            f"or 'identify' resolved first), got {c.gust_lag_s!r}")
    if mode == "speed-linear" and c.adaptive_horizon:
        raise ScenarioError("controller.adaptive_horizon: the C export of speed-linear flies "
                            "the fixed horizon only, got true")
    if scenario.events or scenario.moving_target is not None:
        raise ScenarioError("events: the C export flies one reference; this scenario replans")


def _c_double(v: float) -> str:
    v = float(v)
    if math.isinf(v):
        return "INFINITY" if v > 0 else "-INFINITY"
    return repr(v)


def _c_array(name: str, ctype: str, values: Any) -> str:
    a = np.asarray(values).ravel()
    items = [_c_double(v) if ctype == "double" else str(int(v)) for v in a] or ["0"]
    lines = ["    " + ", ".join(items[i:i + 6]) for i in range(0, len(items), 6)]
    return f"const {ctype} {name}[{len(items)}] = {{\n" + ",\n".join(lines) + "\n};\n"


def _daqp_arena_bytes(n: int, m: int) -> int:
    """Bytes that DAQP's set-up takes for ``n`` variables and ``m`` constraints of which
    ``n`` are simple bounds (its workspace and LDP: ``allocate_daqp_workspace``,
    ``allocate_daqp_ldp``), each block rounded to 16 bytes, twice over for margin."""
    d, i, mg = 8, 4, m - n
    blocks = [(n + 1) * d] * 5 + [(n + 1) * i, (n + 1) * (n + 2) // 2 * d, n * d, n * d,
                                   n * i, m * d, n * mg * d, max(mg, 1) * d, m * d, m * d,
                                   m * i, (n + 1) * n // 2 * d, n * d, n * d]
    return 2 * sum((b + 15) // 16 * 16 for b in blocks) + 4096


def _write_daqp(out: Path, daqp_source: str | Path | None) -> str:
    """DAQP's C sources into ``out/daqp``: ``src/``, ``include/``, its licence, the heap
    header and one wrapper per source file; returns DAQP's version."""
    from flatmpc.codegen.daqp_source import daqp_csrc

    csrc, version = daqp_csrc(daqp_source)
    dq = out / "daqp"
    shutil.copytree(csrc / "include", dq / "include", ignore=shutil.ignore_patterns("CMake*"))
    shutil.copytree(csrc / "src", dq / "src", ignore=shutil.ignore_patterns("CMake*"))
    lic = csrc.parent / "LICENSE"
    if lic.is_file():
        shutil.copy(lic, dq / "LICENSE")
    pkg = resources.files("flatmpc.codegen") / "c"
    (dq / "fmpc_daqp_heap.h").write_text((pkg / "fmpc_daqp_heap.h").read_text())
    for src in sorted((dq / "src").glob("*.c")):
        (dq / f"fmpc_{src.name}").write_text(
            f"/* Generated by flatmpc codegen: DAQP's {src.name} with its allocations on the "
            f"controller's static arena. */\n#include \"fmpc_daqp_heap.h\"\n"
            f"#include \"src/{src.name}\"\n")
    return version


def generate(scenario: Scenario, trajectory: Trajectory, mode: str, out: str | Path,
             *, force: bool = False, plant: Plant | None = None,
             daqp_source: str | Path | None = None) -> GeneratedProject:
    """Write the C project of the scenario's ``mode`` controller to ``out``.

    Parameters
    ----------
    scenario : Scenario
        Limits, controller settings and (for the benchmark's flight) the simulation's wind.
        The controller's ``"identify"`` and ``"auto"`` settings (turn gain, response
        delay, gust lag, gust filter) are resolved first, on ``plant``
        (:func:`~flatmpc.control.identify.identify`).
    trajectory : Trajectory
        The planned reference (3-DOF UAV flat system).
    mode : {"tracking", "path", "speed-linear"}
    out : path
        The project's directory (created; an existing non-empty directory needs ``force``).
    force : bool
        Overwrite an existing project.
    plant : Plant, optional
        The vehicle the exported controller is identified on; default the scenario's
        own (:func:`~flatmpc.sim.runner.make_plant`).
    daqp_source : path, optional
        DAQP's source distribution (a ``.tar.gz`` or its folder) for ``qp_solver =
        "daqp"``; by default it is found or downloaded
        (:func:`~flatmpc.codegen.daqp_source.daqp_csrc`).

    Returns
    -------
    GeneratedProject

    Raises
    ------
    ScenarioError
        A mode or setting the C export does not support, or an existing ``out``.
    CodegenError
        DAQP's C sources cannot be had.
    """
    from flatmpc import __version__
    from flatmpc.control.modes import make_controller
    from flatmpc.control.identify import identify
    from flatmpc.sim.runner import join_state, make_plant

    out = Path(out)
    if out.exists() and any(out.iterdir()) and not force:
        raise ScenarioError(f"--out: {str(out)!r} exists and is not empty (use --force to overwrite)")
    scenario = identify(scenario, trajectory, make_plant(scenario) if plant is None else plant)
    _check_supported(scenario, mode)
    ctrl: Any = make_controller(mode, scenario, trajectory)
    prob, models, mpc = ctrl.problem, ctrl.models, ctrl.mpc
    s = scenario.controller
    lim = scenario.limits
    sys_ = trajectory.system
    N = ctrl.N
    n_q = 3 if mode == "speed-linear" else 2          # the QP's inputs: (v_a, Φ[, α])
    if ((mpc.n_x, mpc.n_u) != (3, n_q) or mpc._soft_idx.size
            or mpc._rate_idx.tolist() != [0, 1] or np.any(mpc._s1[2:] != 0.0)):
        raise ScenarioError("controller: the C export needs the 3-state QP of (v_a, Φ) (and α "
                            "without a rate limit or rate weight), both rate-limited, and no "
                            "state box")
    hz = ctrl.horizons[N]
    h = hz.h
    dts = sorted(models.tables)
    stage_tab = [dts.index(float(v)) for v in h]
    table = models.table
    timing = models.timing
    sampler = models.sampler
    clock = ctrl.clock
    retimed = hasattr(clock, "retimer")
    turn_k = float(ctrl.turn.k)
    u_min, u_max, du_first, du_stage = prob.input_limits(
        N, *ctrl.turn.plan_limits(lim.bank, lim.bank_rate))
    sp = trajectory.spline
    k = int(sp.k)
    nt = sp.t.size
    nc = nt - k - 1
    coef = np.asarray(sp.c, float)[:nc, :2]
    if k > 15:
        raise ScenarioError(f"trajectory: the C export evaluates splines up to degree 15, got {k}")
    # the benchmark's flight: on the reference at t0, crabbed into the scenario's wind
    heading0, airspeed0 = join_state(scenario, trajectory, trajectory.t0)
    p0 = trajectory.flat(trajectory.t0)[0]
    h0 = float(trajectory.altitude_at(trajectory.t0)[0])
    start = [float(p0[0]), float(p0[1]), heading0, h0, airspeed0, 0.0]
    wind = scenario.simulation.wind.vector
    cp = clock.closest if retimed else None
    path = ctrl.path

    scalars: list[tuple[str, str, Any]] = [
        ("double", "fmpc_t0", trajectory.t0), ("double", "fmpc_tf", trajectory.tf),
        ("double", "fmpc_g", float(sys_.g)), ("double", "fmpc_Te", ctrl.Te),
        ("double", "fmpc_grid_h", sampler.h),
        ("double", "fmpc_margin", timing.margin), ("double", "fmpc_share", timing.share),
        ("double", "fmpc_v_min", lim.airspeed_min), ("double", "fmpc_v_max", lim.airspeed_max),
        ("double", "fmpc_a_max", lim.airspeed_rate),
        ("double", "fmpc_scale", mpc._scale), ("double", "fmpc_sps0", mpc.steps_per_stage[0]),
        ("int", "fmpc_riccati", int(s.terminal == "riccati")),
        ("int", "fmpc_path_frame", int(prob.path_frame)),
        ("int", "fmpc_last_tab", dts.index(float(h[-1]))),
        ("int", "fmpc_use_gust_decay", int(hz._gust_decay is not None)),
        ("int", "fmpc_r_dyn", mpc._r_dyn.start), ("int", "fmpc_r_box", mpc._r_box.start),
        ("int", "fmpc_r_rate", mpc._r_rate.start),
        ("double", "fmpc_bank", lim.bank), ("double", "fmpc_bank_rate", lim.bank_rate),
        ("double", "fmpc_wind_tau", ctrl._estimator.time_constant),
        ("double", "fmpc_gust_tau", ctrl._estimator.gust_time_constant or 0.0),
        ("double", "fmpc_wind_tol", models.wind_tol),
        ("int", "fmpc_wind_model", int(bool(s.wind_model))),
        ("int", "fmpc_clock_retimed", int(retimed)),
        ("double", "fmpc_retime_threshold", clock.threshold if retimed else 0.0),
        ("double", "fmpc_cp_window", cp.window_s if cp else 1.0),
        ("double", "fmpc_cp_tol", cp.tol if cp else 1e-7),
        ("int", "fmpc_cp_max_iter", cp.max_iter if cp else 8),
        ("double", "fmpc_capture_distance", path.capture_distance),
        ("double", "fmpc_capture_max", path.capture_max),
        ("double", "fmpc_capture_gain", path.capture_gain),
        ("double", "fmpc_turn_k", turn_k),
        ("double", "fmpc_lead", float(ctrl.lead)),
        ("double", "fmpc_sim_t_end", trajectory.tf + scenario.simulation.margin_s),
    ]
    arrays: list[tuple[str, str, Any]] = [
        ("double", "fmpc_knots", sp.t), ("double", "fmpc_coef", coef),
        ("double", "fmpc_lin_times", table.times), ("double", "fmpc_tab_dt", dts),
        ("int", "fmpc_stage_tab", stage_tab),
        ("double", "fmpc_feat_scale", [*table.state_scale.tolist(), *table.input_scale.tolist()]),
        ("double", "fmpc_stage_h", h), ("double", "fmpc_offsets", hz.offsets),
        ("double", "fmpc_gust_decay", (hz._gust_decay[:, 0] if hz._gust_decay is not None
                                       else np.zeros(N))),
        ("double", "fmpc_Q", prob.Q), ("double", "fmpc_R", prob.R),
        ("double", "fmpc_u_min", u_min), ("double", "fmpc_u_max", u_max),
        ("double", "fmpc_du_first", du_first),
        ("double", "fmpc_du_stage", np.asarray(du_stage, float).reshape(N - 1, n_q)[:, :2]),
        ("double", "fmpc_lim_u_min", lim.u_min), ("double", "fmpc_lim_u_max", lim.u_max),
        ("double", "fmpc_s1", mpc._s1), ("double", "fmpc_stage_ends", mpc._stage_ends),
        ("int", "fmpc_posA", mpc._posA), ("int", "fmpc_posB", mpc._posB),
        ("int", "fmpc_pterm_pos", mpc._p_term_pos), ("int", "fmpc_pterm_iu", mpc._p_term_iu),
        ("int", "fmpc_pterm_ju", mpc._p_term_ju),
        ("int", "fmpc_qstage_pos", mpc._q_stage_pos), ("int", "fmpc_qstage_i", mpc._q_stage_i),
        ("int", "fmpc_qstage_j", mpc._q_stage_j),
        ("double", "fmpc_P0", mpc._P_term), ("double", "fmpc_Px0", mpc._Px),
        ("double", "fmpc_Ax0", mpc._Ax), ("double", "fmpc_l0", np.maximum(mpc._l, -1e30)),
        ("double", "fmpc_u0", np.minimum(mpc._u, 1e30)), ("double", "fmpc_q0", mpc._q),
        ("double", "fmpc_sim_start", start), ("double", "fmpc_sim_wind", wind),
    ]
    n_grid = sampler.n
    n_cp = cp._n if cp else 2
    sizes = {"FMPC_NX": 3, "FMPC_NU": 2, "FMPC_NQ": n_q, "FMPC_ALPHA": int(n_q == 3),
             "FMPC_N": N, "FMPC_SPL_K": k, "FMPC_SPL_NT": nt, "FMPC_SPL_NC": nc,
             "FMPC_GRID_N": n_grid, "FMPC_CP_N": n_cp,
             "FMPC_NLIN": table.n_lin, "FMPC_NTAB": len(dts), "FMPC_NVAR": mpc.n_var,
             "FMPC_NCON": mpc.n_con, "FMPC_NPX": mpc._Px.size, "FMPC_NAX": mpc._Ax.size,
             "FMPC_NQS": mpc._q_stage_i.size}
    solver = s.qp_solver
    cq = mpc._condensed
    if solver == "daqp":
        if cq is None:                                        # pragma: no cover
            raise ScenarioError("controller.qp_solver = 'daqp': the controller has no "
                                "condensed QP")
        ng, nw = cq._gen_rows.size, cq.n_free
        sizes |= {"FMPC_QP_NE": cq.n_elim, "FMPC_QP_NG": ng,
                  "FMPC_QP_NB": cq._bound_rows.size,
                  "FMPC_DAQP_ARENA": _daqp_arena_bytes(nw, nw + ng)}
        scalars += [("int", "fmpc_qp_eq0", int(cq._eq[0])),
                    ("int", "fmpc_daqp_iter_limit", int(cq.settings["iter_limit"])),
                    ("double", "fmpc_daqp_primal_tol", float(cq.settings["primal_tol"])),
                    ("double", "fmpc_daqp_dual_tol", float(cq.settings["dual_tol"]))]
        arrays += [("int", "fmpc_qp_P_lin", cq._P_lin), ("int", "fmpc_qp_A_lin", cq._A_lin),
                   ("int", "fmpc_qp_gen_rows", cq._gen_rows),
                   ("int", "fmpc_qp_bound_rows", cq._bound_rows),
                   ("int", "fmpc_qp_bound_vars", cq._bound_vars)]

    if out.exists() and force:
        shutil.rmtree(out)
    for sub in ("src", "include", "bench", "test"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    # --- the scenario's numbers ---------------------------------------------------------
    hdr = ["/* Generated by flatmpc codegen: the numbers of one scenario. Do not edit. */",
           "#ifndef FLATMPC_DATA_H", "#define FLATMPC_DATA_H", ""]
    hdr += [f"#define {k_} {v}" for k_, v in sizes.items()]
    hdr += [f'#define FMPC_MODE "{mode}"', ""]
    hdr += [f"extern const {t} {n};" for t, n, _ in scalars]
    hdr += [f"extern const {t} {n}[];" for t, n, _ in arrays]
    hdr += ["", "#endif", ""]
    (out / "src" / "flatmpc_data.h").write_text("\n".join(hdr))
    body = ["/* Generated by flatmpc codegen: the numbers of one scenario. Do not edit. */",
            "#include <math.h>", '#include "flatmpc_data.h"', ""]
    for t, n, v in scalars:
        body.append(f"const {t} {n} = {_c_double(v) if t == 'double' else int(v)};")
    body.append("")
    for t, n, v in arrays:
        body.append(_c_array(n, t, v))
    (out / "src" / "flatmpc_data.c").write_text("\n".join(body))
    # --- the QP's solver ------------------------------------------------------------------
    pkg = resources.files("flatmpc.codegen") / "c"
    if solver == "daqp":
        solver_info: dict[str, Any] = {"daqp": _write_daqp(out, daqp_source),
                                       "daqp_iter_limit": int(cq.settings["iter_limit"])}
    else:            # OSQP's own code generation, of the solver as the controller set it up
        import osqp

        mpc.reset()
        mpc._solver.codegen(str(out / "osqp"), parameters="matrices", prefix="fmpc_",
                            force_rewrite=True)
        for extra in ("emosqp.c", "setup.py", "bindings.cpp", "CMakeLists.txt", "Makefile"):
            f = out / "osqp" / extra
            if f.exists():
                f.unlink()
        solver_info = {"osqp": osqp.__version__,
                       "osqp_check_termination": int(mpc._settings["check_termination"]),
                       "osqp_max_iter": int(mpc._settings["max_iter"])}
    # --- the controller, the programs and the build -----------------------------------------
    dest = {"flatmpc_controller.c": out / "src", "flatmpc_controller.h": out / "include",
            "flatmpc_bench.c": out / "bench", "flatmpc_test.c": out / "test",
            "flatmpc_qp.h": out / "src"}
    for name in _TEMPLATES:
        (dest[name] / name).write_text((pkg / name).read_text())
    qp_c = f"flatmpc_qp_{solver}.c"
    (out / "src" / qp_c).write_text((pkg / qp_c).read_text())
    cmake = (pkg / "CMakeLists.txt").read_text()
    cmake = (cmake.replace("@FMPC_QP_BUILD@", (pkg / f"qp_{solver}.cmake").read_text())
             .replace("@FMPC_QP_SOURCE@", qp_c).replace("@FMPC_QP_LIB@", f"fmpc_{solver}"))
    (out / "CMakeLists.txt").write_text(cmake)

    manifest = {"generator": f"flatmpc {__version__}", "qp_solver": solver, **solver_info,
                "mode": mode, "scenario": scenario.name,
                "trajectory": trajectory_digest(trajectory), "t0": trajectory.t0,
                "tf": trajectory.tf, "horizon": N, "stage_dts": [float(v) for v in h],
                "n_lin": table.n_lin, "turn_gain": turn_k,
                "response_delay_s": float(ctrl.response_delay),
                "gust_lag_s": float(ctrl.gust_lag),
                "gust_filter_s": float(ctrl._estimator.gust_time_constant or 0.0),
                "qp": {"variables": mpc.n_var, "constraints": mpc.n_con},
                "grid": {"reference_step_s": sampler.h, "points": n_grid},
                "start": start, "wind": [float(v) for v in wind]}
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
    return GeneratedProject(out, mode, manifest)
