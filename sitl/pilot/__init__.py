"""The simulated expert pilot: perception, landing strategy and hands (``pilot``), and the
supervisor's take-over decisions (``supervisor``)."""

from sitl.pilot.pilot import PilotConfig, PilotView, SimulatedPilot

__all__ = ["PilotConfig", "PilotView", "SimulatedPilot"]
