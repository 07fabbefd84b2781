"""Pure-Python quadrotor SITL: dynamics, pad, sensors, simulated pilot, endpoints.

Importing :mod:`sitl` registers the Gymnasium environment ``aerolearn/Landing-v0``
(:class:`sitl.env.LandingEnv`) explicitly, here and nowhere else. The entry point is a
string, so nothing heavier than Gymnasium's registry is imported until ``gymnasium.make``.
Nothing else is re-exported: submodules import ``sitl.state`` and must not pull the
simulator in through this package file.
"""

import gymnasium

LANDING_ENV_ID = "aerolearn/Landing-v0"

if LANDING_ENV_ID not in gymnasium.registry:
    gymnasium.register(id=LANDING_ENV_ID, entry_point="sitl.env:LandingEnv")
