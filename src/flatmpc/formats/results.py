"""Files: trajectories and results as ``.npz``, flights as CSV, metrics as JSON.

Every writer is atomic: it writes a temporary file in the target's directory and moves
it over the target with ``os.replace``, so a reader never sees a half-written file and
an interrupted run leaves the previous file intact. Readers raise
:class:`~flatmpc.errors.TrajectoryFileError` / :class:`~flatmpc.errors.ResultFileError`
naming the path and what is wrong (missing, truncated, foreign, other version). No
pickles are written or read.
"""

from __future__ import annotations

import contextlib
import csv
import io as _io
import json
import os
import tempfile
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np

from flatmpc.errors import ResultFileError, TrajectoryFileError
from flatmpc.models.flat import FlatSystem
from flatmpc.sim.loop import SimResult
from flatmpc.planning.trajectory import Trajectory

__all__ = [
    "FLIGHT_COLUMNS",
    "atomic_write",
    "atomic_write_text",
    "load_result",
    "load_trajectory",
    "provenance",
    "save_result",
    "save_trajectory",
    "write_flight_csv",
    "write_json",
]

#: Leading columns of ``flight.csv`` (SI units; ``v_a, phi`` are the commanded inputs).
FLIGHT_COLUMNS = ("t", "x", "y", "z", "psi", "v_a", "phi", "x_ref", "y_ref", "psi_ref",
                  "v_a_ref", "phi_ref", "v_a_meas", "phi_meas", "tau", "tau_c", "alpha",
                  "cell", "status", "solve_ms")


def default_file_mode() -> int:
    """``0o666`` less the process umask: the mode ``open()`` would give a new file."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike[str], mode: str = "wb") -> Iterator[IO[Any]]:
    """Open a temporary file next to ``path``; on success move it over ``path``.

    On an exception the temporary file is removed and ``path`` is left untouched.
    """
    target = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent or ".")
    os.chmod(tmp, default_file_mode())   # mkstemp makes 0600; results are for everyone to read
    try:
        with os.fdopen(fd, mode, **({} if "b" in mode else {"newline": "", "encoding": "utf-8"})) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _savez(path: str | os.PathLike[str], arrays: dict[str, np.ndarray]) -> None:
    buf = _io.BytesIO()
    np.savez_compressed(buf, **arrays)
    with atomic_write(path, "wb") as f:
        f.write(buf.getvalue())


def _loadz(path: str | os.PathLike[str], err: type[Exception]) -> dict[str, Any]:
    try:
        with open(path, "rb") as fh:
            z = np.load(fh, allow_pickle=False)
            if not isinstance(z, np.lib.npyio.NpzFile):
                raise err(f"{path}: a single array (.npy), expected a .npz archive")
            with z:
                return {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise err(f"{path}: no such file") from None
    except IsADirectoryError:
        raise err(f"{path}: is a directory, expected a .npz file") from None
    except PermissionError:
        raise err(f"{path}: permission denied") from None
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError) as e:
        raise err(f"{path}: not a readable .npz file (truncated or foreign: {e})") from None


# --------------------------------------------------------------------------- trajectory
def save_trajectory(path: str | os.PathLike[str], traj: Trajectory) -> None:
    """Write ``traj`` (exact knots and coefficients, :meth:`Trajectory.to_dict`) as ``.npz``."""
    d = traj.to_dict()
    _savez(path, {k: np.asarray(v) for k, v in d.items()})


def load_trajectory(path: str | os.PathLike[str], system: FlatSystem | None = None) -> Trajectory:
    """Read a trajectory written by :func:`save_trajectory`.

    Raises
    ------
    TrajectoryFileError
        If the file is missing, truncated, not a flatmpc trajectory, or of another version.
    """
    data = _loadz(path, TrajectoryFileError)
    try:
        return Trajectory.from_dict(data, system)
    except TrajectoryFileError as e:
        raise TrajectoryFileError(f"{path}: {e}") from None


# --------------------------------------------------------------------------- result
def save_result(path: str | os.PathLike[str], result: SimResult) -> None:
    """Write a :class:`~flatmpc.sim.loop.SimResult` as ``.npz`` (metadata as JSON text)."""
    d = result.to_dict()
    arrays: dict[str, np.ndarray] = {}
    for k, v in d.items():
        if k == "meta":
            arrays["meta_json"] = np.asarray(json.dumps(v, default=_json_default))
        elif k == "extras":
            for ek, ev in v.items():
                arrays[f"extra__{ek}"] = np.asarray(ev)
        else:
            arrays[k] = np.asarray(v)
    _savez(path, arrays)


def load_result(path: str | os.PathLike[str]) -> SimResult:
    """Read a result written by :func:`save_result`.

    Raises
    ------
    ResultFileError
        If the file is missing, truncated, not a flatmpc result, or of another version.
    """
    data = _loadz(path, ResultFileError)
    try:
        meta = json.loads(str(data.pop("meta_json"))) if "meta_json" in data else {}
    except json.JSONDecodeError as e:
        raise ResultFileError(f"{path}: metadata is not valid JSON ({e})") from None
    extras = {k[len("extra__"):]: data.pop(k) for k in list(data) if k.startswith("extra__")}
    data["meta"] = meta
    data["extras"] = extras
    try:
        return SimResult.from_dict(data)
    except ResultFileError as e:
        raise ResultFileError(f"{path}: {e}") from None


# --------------------------------------------------------------------------- csv / json
def write_flight_csv(path: str | os.PathLike[str], result: SimResult) -> None:
    """One row per controller step: :data:`FLIGHT_COLUMNS`, then any extras.

    ``z`` is the altitude [m]; ``v_a, phi`` the commanded inputs; ``v_a_meas, phi_meas``
    the measured ones; ``*_ref`` the planned reference at the step's virtual time;
    ``status`` a :class:`~flatmpc.control.base.SolverStatus` code; ``solve_ms`` the
    optimisation time. Extras of shape ``(n, k)`` become columns ``name_0..name_{k-1}``.
    """
    n = result.steps
    cols: list[tuple[str, np.ndarray]] = [
        ("t", result.t), ("x", result.y[:, 0]), ("y", result.y[:, 1]), ("z", result.y[:, 3]),
        ("psi", result.y[:, 2]), ("v_a", result.u[:, 0]), ("phi", result.u[:, 1]),
        ("x_ref", result.x_ref[:, 0]), ("y_ref", result.x_ref[:, 1]), ("psi_ref", result.x_ref[:, 2]),
        ("v_a_ref", result.u_ref[:, 0]), ("phi_ref", result.u_ref[:, 1]),
        ("v_a_meas", result.y[:, 4]), ("phi_meas", result.y[:, 5]),
        ("tau", result.tau), ("tau_c", result.tau_c), ("alpha", result.alpha),
        ("cell", result.cell), ("status", result.status), ("solve_ms", 1e3 * result.solve_s),
    ]
    for k, v in result.extras.items():
        a = np.asarray(v).reshape(n, -1)
        cols += [(f"{k}_{i}", a[:, i]) for i in range(a.shape[1])]
    names = [c[0] for c in cols]
    ints = {"cell", "status"}
    with atomic_write(path, "w") as f:
        w = csv.writer(f)
        w.writerow(names)
        data = [c[1] for c in cols]
        for i in range(n):
            w.writerow([int(col[i]) if nm in ints else repr(float(col[i]))
                        for nm, col in zip(names, data)])


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def provenance() -> str:
    """What writes a report, for its header: ``"flatmpc VERSION, DATE, MACHINE, N cores,
    Python VERSION"``."""
    import platform
    import time

    from flatmpc import __version__

    return (f"flatmpc {__version__}, {time.strftime('%Y-%m-%d')}, {platform.machine()}, "
            f"{os.cpu_count()} cores, Python {platform.python_version()}")


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    with atomic_write(path, "w") as f:
        f.write(text)


def write_json(path: str | os.PathLike[str], obj: Any) -> None:
    """Write ``obj`` as indented JSON, atomically (NumPy scalars and arrays allowed)."""
    with atomic_write(path, "w") as f:
        json.dump(obj, f, indent=2, default=_json_default)
        f.write("\n")
