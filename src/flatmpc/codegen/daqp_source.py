"""DAQP's C sources for the C export, from the source distribution of the installed
``daqp`` package, so that the exported solver is the one the Python controller runs.

Where they come from, in order:

1. ``source``: the ``--daqp-source`` option, a ``daqp-<version>.tar.gz`` or the folder it
   unpacks to;
2. the environment variable ``FLATMPC_DAQP_SOURCE`` (the same);
3. flatmpc's cache, ``$XDG_CACHE_HOME/flatmpc`` (default ``~/.cache/flatmpc``), where a
   previous export unpacked it;
4. ``pip download daqp==<installed version> --no-binary daqp``, into the cache.

The distribution's version must be the installed package's.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

from flatmpc.errors import CodegenError

__all__ = ["ENV_VAR", "cache_dir", "daqp_csrc", "installed_version"]

#: The environment variable naming DAQP's source distribution.
ENV_VAR = "FLATMPC_DAQP_SOURCE"


def installed_version() -> str:
    """The installed ``daqp`` package's version."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("daqp")
    except PackageNotFoundError:
        raise CodegenError("controller.qp_solver = 'daqp': the daqp package is not "
                           "installed (pip install daqp)") from None


def cache_dir() -> Path:
    """flatmpc's cache folder (``$XDG_CACHE_HOME/flatmpc``, default ``~/.cache/flatmpc``)."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "flatmpc"


def _csrc_of(root: Path) -> Path | None:
    """The ``csrc`` folder (with ``src/daqp.c`` and ``include/api.h``) under ``root``."""
    for c in (root / "csrc", *sorted(root.glob("*/csrc"))):
        if (c / "src" / "daqp.c").is_file() and (c / "include" / "api.h").is_file():
            return c
    return None


def _unpack(tarball: Path, into: Path, what: str) -> Path:
    try:
        with tarfile.open(tarball) as tf:
            tf.extractall(into, filter="data")
    except (OSError, tarfile.TarError) as e:
        raise CodegenError(f"{what}: cannot unpack {str(tarball)!r}: {e}") from None
    csrc = _csrc_of(into)
    if csrc is None:
        raise CodegenError(f"{what}: {str(tarball)!r} holds no DAQP C sources (csrc/)")
    return csrc


def _version_of(csrc: Path) -> str | None:
    pkg = csrc.parent / "PKG-INFO"
    if pkg.is_file():
        for line in pkg.read_text(errors="replace").splitlines():
            if line.startswith("Version:"):
                return line.split(":", 1)[1].strip()
    return None


def _from_given(src: Path, what: str, want: str) -> Path:
    if not src.exists():
        raise CodegenError(f"{what}: {str(src)!r} does not exist")
    if src.is_dir():
        csrc = _csrc_of(src)
        if csrc is None:
            raise CodegenError(f"{what}: {str(src)!r} holds no DAQP C sources (csrc/)")
    else:
        csrc = _unpack(src, Path(tempfile.mkdtemp(prefix="flatmpc-daqp-")), what)
    got = _version_of(csrc)
    if got is not None and got != want:
        raise CodegenError(f"{what}: DAQP {got} in {str(src)!r}, but the installed daqp is "
                           f"{want} (the export must run the Python controller's solver)")
    return csrc


def daqp_csrc(source: str | Path | None = None) -> tuple[Path, str]:
    """The folder of DAQP's C sources (``src/``, ``include/``, beside its ``LICENSE``) and
    their version.

    Raises
    ------
    CodegenError
        The sources cannot be had (named: the option, the variable, the download).
    """
    want = installed_version()
    if source is not None:
        return _from_given(Path(source), "--daqp-source", want), want
    env = os.environ.get(ENV_VAR)
    if env:
        return _from_given(Path(env), ENV_VAR, want), want
    cached = cache_dir() / f"daqp-{want}"
    csrc = _csrc_of(cached) if cached.is_dir() else None
    if csrc is not None:
        return csrc, want
    with tempfile.TemporaryDirectory(prefix="flatmpc-daqp-") as tmp:
        cmd = [sys.executable, "-m", "pip", "download", f"daqp=={want}", "--no-binary",
               "daqp", "--no-deps", "--quiet", "-d", tmp]
        r = subprocess.run(cmd, capture_output=True, text=True)
        tarballs = sorted(Path(tmp).glob("daqp-*.tar.gz"))
        if r.returncode != 0 or not tarballs:
            tail = (r.stderr or r.stdout).strip().splitlines()[-1:] or ["no sdist"]
            raise CodegenError(f"the C export with qp_solver = 'daqp' needs DAQP {want}'s "
                               f"source distribution: `{' '.join(cmd[2:6])}` failed "
                               f"({tail[0]}); give it with --daqp-source or {ENV_VAR}")
        part = cached.with_name(cached.name + ".part")
        shutil.rmtree(part, ignore_errors=True)
        part.mkdir(parents=True)
        _unpack(tarballs[0], part, "pip download")
        shutil.rmtree(cached, ignore_errors=True)
        part.rename(cached)
    csrc = _csrc_of(cached)
    if csrc is None:                              # pragma: no cover - just unpacked
        raise CodegenError(f"{str(cached)!r}: no DAQP C sources after unpacking")
    return csrc, want
