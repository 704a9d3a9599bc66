"""JSBSim aircraft as plants: its shipped aircraft or a user's own folder.

:class:`~flatmpc.sim.jsbsim.plant.JSBSimPlant` flies a JSBSim model under an autopilot
whose gains come from the model itself (:func:`~flatmpc.sim.jsbsim.design.design_autopilot`:
JSBSim's trim and linearisation, pole placement by the surfaces' authority), in JSBSim's
own atmosphere (steady wind, MIL-F-8785C turbulence). :func:`~flatmpc.sim.jsbsim.envelope.
check_envelope` refuses limits the aircraft cannot fly. JSBSim (PyPI ``jsbsim``) is an
optional dependency: ``pip install 'flatmpc[jsbsim]'``.
"""

from flatmpc.sim.jsbsim.design import AircraftDesign, JSBSimAutopilotDesign, design_autopilot
from flatmpc.sim.jsbsim.envelope import check_envelope
from flatmpc.sim.jsbsim.fdm import Aircraft
from flatmpc.sim.jsbsim.plant import JSBSimPlant

__all__ = ["Aircraft", "AircraftDesign", "JSBSimAutopilotDesign", "JSBSimPlant",
           "check_envelope", "design_autopilot"]
