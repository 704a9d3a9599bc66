"""Build a generated C project with CMake (:func:`build`) and find its shared library."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

from flatmpc.errors import CodegenError

__all__ = ["build", "find_library", "toolchain"]


def toolchain() -> str | None:
    """``None`` when CMake and a C compiler are available, else what is missing."""
    if shutil.which("cmake") is None:
        return "cmake is not installed (e.g. apt-get install cmake, or pip install cmake)"
    if not any(shutil.which(c) for c in ("cc", "gcc", "clang")):
        return "no C compiler (cc, gcc or clang) is installed"
    return None


def find_library(project: str | Path) -> Path:
    """The shared library of a built project (``build/libflatmpc_controller.so``, ``.dylib``
    or ``flatmpc_controller.dll``).

    Raises
    ------
    CodegenError
        If the project has not been built.
    """
    p = Path(project)
    names = ("libflatmpc_controller.so", "libflatmpc_controller.dylib", "flatmpc_controller.dll")
    for d in (p / "build", p / "build" / "Release", p):
        for n in names:
            if (d / n).exists():
                return d / n
    raise CodegenError(f"--controller: no compiled controller in {str(p)!r} (expected "
                       f"build/libflatmpc_controller.so; run `flatmpc codegen ... --build`, or "
                       f"cmake -S {p} -B {p}/build && cmake --build {p}/build)")


def build(project: str | Path, *, jobs: int = 2, quiet: bool = True) -> Path:
    """Configure and build ``project`` in ``project/build`` (Release); returns the shared
    library's path. The compiler's output is kept in ``build/build.log``.

    Raises
    ------
    CodegenError
        If CMake or a compiler is missing, or the build fails (with its last output lines).
    """
    p = Path(project)
    missing = toolchain()
    if missing:
        raise CodegenError(f"codegen --build: {missing}")
    b = p / "build"
    log: list[str] = []
    for cmd in (["cmake", "-S", str(p), "-B", str(b), "-DCMAKE_BUILD_TYPE=Release"],
                ["cmake", "--build", str(b), "-j", str(jobs)]):
        r = subprocess.run(cmd, capture_output=True, text=True)
        log.append(f"$ {' '.join(cmd)}\n{r.stdout}{r.stderr}")
        if not quiet:
            sys.stderr.write(r.stdout + r.stderr)
        if r.returncode != 0:
            tail = "\n".join((r.stdout + r.stderr).strip().splitlines()[-15:])
            raise CodegenError(f"codegen --build: `{' '.join(cmd)}` failed:\n{tail}")
    (b / "build.log").write_text("\n".join(log))
    return find_library(p)
