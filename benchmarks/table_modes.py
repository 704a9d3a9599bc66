"""The table of the modes under wind: every mode under four winds, measured from the CLI.

Run: ``python benchmarks/table_modes.py [--jobs 2] [--out table.md] [--markdown PAGE]`` (``--out`` also
writes every run's metrics to ``table.json``). Each case is one
``flatmpc simulate SCENARIO --mode MODE --wind WIND --json`` in a subprocess (``--jobs``
at a time): the modes ``tracking``, ``path``, ``speed``, ``speed-linear`` and ``l1`` on the
``paper`` scenario (the default, well-posed controller), and ``tracking`` and ``path``
with the chapter's literal tuning (``paper-literal``), under no wind, 5 m/s from the east
(``5@90``) and 8 m/s from the south-west (``8@225``) and from the north (``8@0``),
starting on the reference, each scenario with ``simulation.margin_s`` raised to
``--margin`` (default 120 s: under 8 m/s the wind-feasible timing needs more than the
built-in 30 s past the end of the reference); and the path-following modes and ``l1`` from the chapter's far
start (−30, −800, 150) under 5 m/s from the east (Fig. 8.9). Prints a Markdown table
(and writes it to ``--out``).
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from importlib import resources
from pathlib import Path

WINDS = (("none", "0,0"), ("5 m/s from E", "5@90"), ("8 m/s from SW", "8@225"),
         ("8 m/s from N", "8@0"))
CASES = ([("paper", m) for m in ("tracking", "path", "speed", "speed-linear", "l1")]
         + [("paper-literal", m) for m in ("tracking", "path")])
#: The chapter's Fig. 8.9: path following from (−30, −800, 150) under 5 m/s from the east.
FAR_START = "-30,-800,150"
FAR_CASES = ("path", "speed", "speed-linear", "l1")
#: Time flown past the end of the reference: under 8 m/s the wind-feasible timing flies
#: the paper path in up to ~200 s (146 s nominal); pinned here to the 120 s that is now
#: also the scenarios' default, so the table does not move with that default.
MARGIN_S = 120.0
COLUMNS = ("completed", "max_waypoint_miss_m", "path_error_rms_m", "path_error_max_m",
           "flight_time_s", "solve_ms_median")


def run_case(scenario: str, mode: str, wind: str, start: str | None = None) -> dict:
    """One CLI run; its JSON metrics (or ``{"error": ...}``)."""
    cmd = ["flatmpc", "simulate", scenario, "--mode", mode, "--wind", wind, "--json"]
    if start is not None:
        cmd.append(f"--start={start}")          # "=": the value starts with a minus sign
    t0 = time.perf_counter()
    p = subprocess.run(cmd, check=False, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        return {"error": (p.stderr.strip().splitlines() or [f"exit {p.returncode}"])[-1],
                "wall": wall}
    out = json.loads(p.stdout.strip().splitlines()[-1])
    out["wall"] = wall
    return out


def with_margin(name: str, margin_s: float, folder: Path) -> Path:
    """A copy of the built-in scenario ``name`` with ``simulation.margin_s = margin_s``."""
    text = (resources.files("flatmpc") / "scenarios" / f"{name}.toml").read_text()
    text = re.sub(r"(?m)^margin_s\s*=.*$\n?", "", text)
    if not re.search(r"(?m)^\[simulation\]", text):
        text += "\n[simulation]\n"
    text = re.sub(r"(?m)^\[simulation\]$", f"[simulation]\nmargin_s = {margin_s!r}", text, count=1)
    path = folder / f"{name}.toml"
    path.write_text(text)
    return path


def _fmt(v: object) -> str:
    if isinstance(v, bool):
        return "yes" if v else "**no**"
    if isinstance(v, float):
        if abs(v) < 1:
            return f"{v:.4f}"              # millimetres: the accurate modes live there
        return f"{v:.3f}" if abs(v) < 10 else f"{v:.1f}"
    return str(v)


def table(rows: list[tuple[str, str, dict]]) -> str:
    """Markdown table of ``(mode label, wind label, metrics)`` rows."""
    head = "| mode | wind | " + " | ".join(COLUMNS) + " |"
    lines = [head, "|" + "---|" * (len(COLUMNS) + 2)]
    for mode, wind, m in rows:
        if "error" in m:
            cells = [f"error: {m['error']}"] + [""] * (len(COLUMNS) - 1)
        else:
            cells = [_fmt(m[c]) for c in COLUMNS]
        lines.append(f"| {mode} | {wind} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=2, help="parallel CLI runs (default 2)")
    ap.add_argument("--out", type=Path, default=None, help="also write the table to this file")
    ap.add_argument("--markdown", metavar="PAGE", default=None,
                    help="also write the table as a results page (docs/results/modes-wind.md)")
    ap.add_argument("--margin", type=float, default=MARGIN_S,
                    help=f"time flown past the end of the reference [s] (default {MARGIN_S:g})")
    args = ap.parse_args()
    jobs = [(sc, mode, wl, w, None) for sc, mode in CASES for wl, w in WINDS]
    jobs += [("paper", mode, "5 m/s from E", "5@90", FAR_START) for mode in FAR_CASES]
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        files = {sc: str(with_margin(sc, args.margin, Path(tmp))) for sc, _ in CASES}
        with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as ex:
            results = list(ex.map(lambda j: run_case(files[j[0]], j[1], j[3], j[4]), jobs))
    rows = []
    for (sc, mode, wl, _, start), m in zip(jobs, results):
        label = mode if sc == "paper" else f"{mode} (paper-literal)"
        if start is not None:
            label += f", start ({start.replace(',', ', ')})"
        rows.append((label, wl, m))
        print(f"{label:28s} {wl:14s} " + ("error: " + m["error"] if "error" in m else
              f"rms {m['path_error_rms_m']:.3f} m, wall {m['wall']:.1f} s"), file=sys.stderr)
    text = table(rows)
    note = (f"\n\n{len(jobs)} runs of `flatmpc simulate <scenario> --mode <mode> --wind <wind> "
            f"--json` (3-DOF plant; start on the reference unless given; the built-in scenarios "
            f"with `margin_s = {args.margin:g}`), {args.jobs} at a time, "
            f"{time.perf_counter() - t0:.0f} s. `solve_ms_median`: the whole controller step "
            f"(wind estimate, clock, references, models and every QP solve) for the MPC "
            f"modes; the guidance law for `l1`.")
    print(text + note)
    if args.markdown:
        from results_page import header, write      # this script's folder is on sys.path

        write(args.markdown, header("All modes under wind", "table_modes.py", None,
                                    time.perf_counter() - t0) + "\n" + text + note)
    if args.out is not None:
        args.out.write_text(text + note + "\n")
        raw = [{"mode": lab, "wind": wl, **m} for lab, wl, m in rows]
        args.out.with_suffix(".json").write_text(json.dumps(raw, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
