"""The simulated expert pilot: settings and belief (``config``), perception, landing strategy
and hands (``pilot``), and the supervisor's take-over decisions (``supervisor``)."""

from sitl.pilot.config import PilotConfig, PilotView
from sitl.pilot.pilot import SimulatedPilot

__all__ = ["PilotConfig", "PilotView", "SimulatedPilot"]
