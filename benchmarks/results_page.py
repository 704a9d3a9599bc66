"""The header and the writing of a results page (``docs/results/*.md``): the benchmark
scripts write their pages with ``--markdown PAGE``, never by hand, and each page says
which commit, date, machine and command measured it."""

from __future__ import annotations

import os
import platform
import subprocess
import sys
import time
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _commit() -> str:
    def git(*args: str) -> str:
        return subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True,
                              text=True).stdout.strip()
    c = git("rev-parse", "--short", "HEAD") or "unknown"
    return c + (" with uncommitted changes" if git("status", "--porcelain", "--", "src",
                                                   "benchmarks") else "")


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _versions(packages: tuple[str, ...]) -> str:
    out = []
    for p in packages:
        try:
            out.append(f"{p} {version(p)}")
        except PackageNotFoundError:
            pass
    return ", ".join(out)


def header(title: str, script: str, argv: list[str] | None, wall_s: float,
           packages: tuple[str, ...] = ("numpy", "scipy", "daqp", "osqp")) -> str:
    """The page's title and the paragraph that names how it was measured."""
    args = " ".join(sys.argv[1:] if argv is None else argv)
    return (f"# {title}\n\n"
            f"Written by `python benchmarks/{script} {args}` ({wall_s:.0f} s wall) at commit "
            f"{_commit()}, {time.strftime('%Y-%m-%d')}, on {_cpu()} ({os.cpu_count()} cores), "
            f"Python {platform.python_version()}, {_versions(packages)}. Do not edit by hand: "
            f"run the command again.\n")


def write(path: str | Path, text: str) -> None:
    """Write the page (its folder made where missing)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(text.rstrip() + "\n", encoding="utf-8")
