"""highalpha: lateral/directional aircraft dynamics at high angle of attack."""

from .aero import AeroModel, DerivativeModel, NonlinearModel, UnsteadyModel, make_aero
from .aircraft import Aircraft
from .actuators import Actuators
from .dynamics import LateralDynamics, StateSpace

__all__ = ["Aircraft", "AeroModel", "UnsteadyModel", "DerivativeModel", "NonlinearModel",
           "make_aero", "LateralDynamics", "StateSpace", "Actuators"]
__version__ = "0.1.0"
