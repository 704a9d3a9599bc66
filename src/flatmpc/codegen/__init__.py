"""Embedded C export of the ``tracking``, ``path`` and ``speed-linear`` controllers
(``flatmpc codegen``).

:func:`generate` writes a self-contained CMake project (:mod:`flatmpc.codegen.generate`
describes its files); :func:`build` compiles it; :class:`CompiledController` flies the
compiled controller through flatmpc's simulator (``flatmpc simulate --controller DIR``).
"""

from flatmpc.codegen.build import build, find_library
from flatmpc.codegen.compiled import CompiledController, manifest_mismatches
from flatmpc.codegen.generate import EXPORTABLE_MODES, GeneratedProject, generate, trajectory_digest

__all__ = ["EXPORTABLE_MODES", "CompiledController", "GeneratedProject", "build",
           "find_library", "generate", "manifest_mismatches", "trajectory_digest"]
