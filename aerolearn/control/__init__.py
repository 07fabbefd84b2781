"""Classical landing controllers (the paper's PID / LQR / MRAC baselines) and the REEF layer.

The baselines fly through the *same action interface as the learned policy*: each tick they
get a :class:`ControlInput` (pad relative to the vehicle in the heading frame, yaw,
estimated altitude, velocity if known) and return a body-velocity / vertical-velocity /
yaw-rate :class:`~aerolearn.core.types.VelocityCommand`. Like the paper's, they are designed for
a *static* pad: no pad-velocity feedforward, so they lag a moving one.

All three share one landing logic, :class:`GuidedLanding` (align over the pad, descend,
slow committed final descent; hold heading), and differ only in the per-axis control law
(:class:`AxisLaw`) that turns a position error into a velocity command:

- ``pid`` (:mod:`aerolearn.control.pid`): PID with velocity (D) feedback and an
  integration zone;
- ``lqr`` (:mod:`aerolearn.control.lqr`): discrete LQR on a double integrator with a
  first-order velocity lag (the autopilot's inner loop);
- ``mrac`` (:mod:`aerolearn.control.mrac`): Lyapunov MRAC with projection.

The REEF layer (:mod:`aerolearn.control.reef`) is not a landing controller: it sits below,
turning velocity setpoints into attitude/throttle for the ROSFlight path.

:data:`BASELINES` is the one registry, ``name -> zero-argument factory``; it is a literal
dict of explicit imports, not filled by registration side effects.

Landing logic (pure :func:`descent_rate_mps`): the horizontal target is the pad centre,
always. Vertically an altitude reference ``h_ref`` moves down at the allowed descent rate,
which is full (``descent_rate_mps``) while the horizontal error is under
``descend_radius_m``, zero beyond ``hold_radius_m`` and linear between; below
``slow_altitude_m`` it blends down to ``final_rate_mps``; under ``final_altitude_m`` the
descent is committed at ``final_rate_mps`` as long as the error is under
``final_radius_m`` (else it holds and corrects). The vertical law tracks ``h_ref`` with the
descent rate as feedforward; ``h_ref`` is kept within ``ref_lead_m`` of the estimate so it
cannot wind up.
"""

from __future__ import annotations

from collections.abc import Callable

from aerolearn.control.landing import (
    AxisLaw,
    ControlInput,
    GuidedLanding,
    LandingController,
    LandingLogicConfig,
    LandingPhase,
    descent_rate_mps,
    wrap_pi,
)

# The registry: explicit imports of the backends, which build on control.landing.
from aerolearn.control.lqr import LqrLanding
from aerolearn.control.mrac import MracLanding
from aerolearn.control.pid import PidLanding

BASELINES: dict[str, Callable[[], LandingController]] = {
    "pid": PidLanding,
    "lqr": LqrLanding,
    "mrac": MracLanding,
}

__all__ = [
    "BASELINES",
    "AxisLaw",
    "ControlInput",
    "GuidedLanding",
    "LandingController",
    "LandingLogicConfig",
    "LandingPhase",
    "descent_rate_mps",
    "wrap_pi",
]
