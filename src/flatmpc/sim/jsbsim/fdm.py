"""A JSBSim aircraft: where its files are, a fresh flight dynamics model of it, its trim.

JSBSim works in feet, knots and slugs; everything here converts at the boundary, so the
rest of flatmpc sees SI units only. JSBSim's log (its banner, the trim's report) is
captured rather than printed, so that ``--json`` output stays clean; the last lines are
quoted in the errors raised here.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flatmpc.errors import ScenarioError
from flatmpc.models.fixedwing import TrimResult

__all__ = ["FT", "KT", "Aircraft", "import_jsbsim", "trim", "TRIM_CONTROLS"]

#: One foot [m].
FT = 0.3048
#: One knot [m/s].
KT = 1852.0 / 3600.0

#: The trim controls JSBSim's trim sets, read back into the autopilot's feed-forward.
TRIM_CONTROLS = ("fcs/pitch-trim-cmd-norm", "fcs/roll-trim-cmd-norm", "fcs/yaw-trim-cmd-norm")


def import_jsbsim() -> Any:
    """The ``jsbsim`` module, with its log captured, or a :class:`ScenarioError` saying
    how to install it."""
    try:
        import jsbsim
    except ImportError:
        raise ScenarioError("simulation.plant = 'jsbsim': the jsbsim package is not installed "
                            "(pip install 'flatmpc[jsbsim]')") from None
    _capture_log(jsbsim)
    return jsbsim


_LOGGERS: dict[int, Any] = {}


def _capture_log(jsbsim: Any) -> None:
    """Route JSBSim's log of this thread to a buffer (its console logger prints to stdout)."""
    import threading

    key = threading.get_ident()
    if key in _LOGGERS or not hasattr(jsbsim, "set_logger"):
        return

    class _Buffer(jsbsim.FGLogger):      # type: ignore[misc, name-defined]
        def __init__(self) -> None:
            super().__init__()
            self.lines: list[str] = []
            self._buf = ""

        def set_level(self, level: Any) -> None:
            self._buf = ""

        def file_location(self, filename: Any, line: Any) -> None:
            pass

        def message(self, text: str) -> None:
            self._buf += text

        def format(self, fmt: Any) -> None:
            pass

        def flush(self) -> None:
            text = self._buf.strip()
            if text:
                self.lines.extend(s.strip() for s in text.splitlines() if s.strip())
                del self.lines[:-50]
            self._buf = ""

    logger = _Buffer()
    jsbsim.set_logger(logger)
    _LOGGERS[key] = logger


def log_tail(n: int = 3) -> str:
    """The last ``n`` lines JSBSim logged in this thread, joined (empty if none)."""
    import threading

    logger = _LOGGERS.get(threading.get_ident())
    return "; ".join(logger.lines[-n:]) if logger is not None else ""


@dataclass(frozen=True)
class Aircraft:
    """A JSBSim aircraft: one of JSBSim's shipped models, or a user's aircraft folder.

    Attributes
    ----------
    name : str
        The model's name (its XML file is ``<folder>/<name>.xml``).
    folder : str or None
        The user's aircraft folder (absolute path), ``None`` for a shipped aircraft.
    """

    name: str
    folder: str | None = None

    @classmethod
    def resolve(cls, spec: str | os.PathLike[str] | Aircraft) -> Aircraft:
        """The aircraft a scenario's ``aircraft`` names: an existing folder holding
        ``<folder name>.xml`` (a user's aircraft, with its ``Engines``/``Systems`` beside),
        else the name of one of JSBSim's shipped aircraft.

        Raises
        ------
        ScenarioError
            If neither exists, naming the shipped aircraft closest to the name.
        """
        if isinstance(spec, Aircraft):
            return spec
        if not isinstance(spec, (str, os.PathLike)) or not str(spec).strip():
            raise ScenarioError(f"simulation.aircraft: expected the name of a JSBSim aircraft or "
                                f"the path of an aircraft folder, got {spec!r}")
        path = Path(spec).expanduser()
        if path.is_dir():
            xml = path / f"{path.resolve().name}.xml"
            if not xml.is_file():
                raise ScenarioError(f"simulation.aircraft: the folder {str(path)!r} has no "
                                    f"{xml.name} (a JSBSim aircraft folder holds <folder "
                                    f"name>.xml)")
            return cls(path.resolve().name, str(path.resolve()))
        jsbsim = import_jsbsim()
        root = Path(jsbsim.get_default_root_dir()) / "aircraft"
        name = str(spec)
        if (root / name / f"{name}.xml").is_file():
            return cls(name)
        shipped = sorted(p.name for p in root.iterdir() if (p / f"{p.name}.xml").is_file())
        import difflib

        close = difflib.get_close_matches(name, shipped, n=3, cutoff=0.4)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        raise ScenarioError(f"simulation.aircraft: {name!r} is neither an aircraft folder nor one "
                            f"of JSBSim's {len(shipped)} shipped aircraft{hint}")

    @property
    def label(self) -> str:
        """The name, with the folder for a user's aircraft."""
        return self.name if self.folder is None else f"{self.name} ({self.folder})"

    def new_fdm(self, dt: float) -> Any:
        """A freshly loaded flight dynamics model at time step ``dt`` [s], its log captured.

        Raises
        ------
        ScenarioError
            If JSBSim cannot load the model.
        """
        jsbsim = import_jsbsim()
        fdm = jsbsim.FGFDMExec(None)
        fdm.set_debug_level(0)
        try:
            if self.folder is None:
                ok = fdm.load_model(self.name)
            else:
                folder = Path(self.folder)
                root = Path(jsbsim.get_default_root_dir())
                engines = folder / "Engines" if (folder / "Engines").is_dir() else root / "engine"
                systems = folder / "Systems" if (folder / "Systems").is_dir() else folder
                ok = fdm.load_model_with_paths(self.name, str(folder.parent), str(engines),
                                               str(systems), True)
        except Exception as exc:   # JSBSim raises its own BaseError or RuntimeError
            raise ScenarioError(f"simulation.aircraft: JSBSim cannot load {self.label}: "
                                f"{exc} {log_tail()}".strip()) from None
        if not ok:
            raise ScenarioError(f"simulation.aircraft: JSBSim cannot load {self.label}: "
                                f"{log_tail() or 'load_model returned false'}")
        fdm.set_dt(float(dt))
        return fdm


def set_initial(fdm: Any, airspeed: float, altitude: float, heading: float = 0.0,
                gamma: float = 0.0) -> None:
    """Set the initial condition: true airspeed [m/s], altitude above sea level [m] (the
    terrain is at 0 m), heading [rad], flight-path angle [rad], wings level, at latitude
    and longitude 0; then :meth:`run_ic`. Turbulence is off (a trim cannot converge in it)."""
    fdm["atmosphere/turb-type"] = 0
    fdm["atmosphere/turbulence/milspec/severity"] = 0
    fdm["ic/lat-geod-deg"] = 0.0
    fdm["ic/long-gc-deg"] = 0.0
    fdm["ic/terrain-elevation-ft"] = 0.0
    fdm["ic/h-sl-ft"] = altitude / FT
    fdm["ic/psi-true-rad"] = heading % (2.0 * math.pi)
    fdm["ic/phi-rad"] = 0.0
    fdm["ic/gamma-rad"] = gamma
    fdm["ic/vt-fps"] = airspeed / FT
    fdm.run_ic()


def start_engines(fdm: Any) -> None:
    """Start every engine (once per model: a restart after a reset spikes the thrust)."""
    fdm["propulsion/set-running"] = -1


def started(aircraft: Aircraft, dt: float, airspeed: float, altitude: float,
            spin_up: int = 0) -> Any:
    """A fresh model of ``aircraft`` at ``airspeed`` [m/s] and ``altitude`` [m]
    (:func:`set_initial`), its engines started and run for ``spin_up`` steps."""
    fdm = aircraft.new_fdm(dt)
    set_initial(fdm, airspeed, altitude)
    start_engines(fdm)
    for _ in range(spin_up):
        fdm.run()
    return fdm


def trim(fdm: Any, airspeed: float, altitude: float, gamma: float = 0.0,
         heading: float = 0.0) -> TrimResult | None:
    """JSBSim's full trim at a true airspeed, altitude, flight-path angle and heading in
    calm air, or ``None`` where it fails. The model is left at the trim (or the attempt)."""
    jsbsim = import_jsbsim()
    set_initial(fdm, airspeed, altitude, heading, gamma)
    fdm["atmosphere/wind-north-fps"] = 0.0
    fdm["atmosphere/wind-east-fps"] = 0.0
    try:
        fdm["simulation/do_simple_trim"] = 1
    except jsbsim.TrimFailureError:
        return None
    return read_trim(fdm, airspeed, residual=0.0)


def read_trim(fdm: Any, airspeed: float, residual: float) -> TrimResult:
    """The model's current controls and attitude as a :class:`TrimResult` (surfaces as
    JSBSim's normalised commands)."""
    return TrimResult(airspeed=float(airspeed), alpha=float(fdm["aero/alpha-rad"]),
                      beta=float(fdm["aero/beta-rad"]), theta=float(fdm["attitude/theta-rad"]),
                      elevator=float(fdm["fcs/elevator-cmd-norm"]),
                      aileron=float(fdm["fcs/aileron-cmd-norm"]),
                      rudder=float(fdm["fcs/rudder-cmd-norm"]),
                      throttle=float(fdm["fcs/throttle-cmd-norm[0]"]), residual=float(residual))


def apply_controls(fdm: Any, elevator: float, aileron: float, rudder: float, throttle: float,
                   throttles: list[str]) -> None:
    """Set the surface commands and every engine's throttle (``throttles``: the property
    names, :func:`throttle_names`)."""
    fdm["fcs/elevator-cmd-norm"] = elevator
    fdm["fcs/aileron-cmd-norm"] = aileron
    fdm["fcs/rudder-cmd-norm"] = rudder
    for name in throttles:
        fdm[name] = throttle


def set_throttle(fdm: Any, throttle: float) -> None:
    """Set every engine's throttle command (outside the hot path: it lists the engines)."""
    for name in throttle_names(fdm):
        fdm[name] = throttle


def throttle_names(fdm: Any) -> list[str]:
    """The throttle-command property of every engine of the model."""
    return [f"fcs/throttle-cmd-norm[{i}]" for i in range(engine_count(fdm))]


def engine_count(fdm: Any) -> int:
    """Number of engines of the model."""
    return int(fdm.get_propulsion().get_num_engines())
