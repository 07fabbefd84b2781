"""An SIH-like truth port for the project's PX4-like emulation (``aerolearn sitl --truth``).

PX4 SIH sends its simulated vehicle as HIL_STATE_QUATERNION at 25 Hz to its truth port;
:class:`TruthPort` does the same for a :class:`~sitl.endpoints.mavlink_vehicle.MavlinkVehicle`
— the simulator's truth while it flies, the parked pose on the floor before the first
take-off — so the pad camera (:mod:`sitl.endpoints.sih_camera`) runs unchanged against the
fast emulation and against real PX4. Paced by the event loop (wall time); at a vehicle
``speed_factor`` other than 1 the stream is still 25 Hz of wall time.
"""

from __future__ import annotations

import asyncio
import math
from typing import Any

from aerolearn.links.mavlink_target import UdpMavlink, parse_udp_url
from sitl.endpoints.sih_truth import GeoOrigin, encode_hil_state


class TruthPort:
    """Streams ``vehicle``'s ground truth as SIH does; :meth:`run` until cancelled."""

    def __init__(self, vehicle: Any, url: str, *, origin: GeoOrigin | None = None,
                 rate_hz: float = 25.0, system_id: int = 1, allow_remote: bool = False) -> None:
        from pymavlink.dialects.v20 import common as mavlink2

        self.vehicle = vehicle
        self.origin = origin or GeoOrigin()
        self.period_s = 1.0 / rate_hz
        self.sent = 0
        self._ep = UdpMavlink(mavlink2.MAVLink(None, system_id, 1),
                              parse_udp_url(url, key="truth_url", allow_remote=allow_remote),
                              lambda msg: None)

    def message(self) -> Any:
        """The HIL_STATE_QUATERNION of the vehicle now."""
        lg = self.vehicle.logic
        if lg.sim_active:
            t = self.vehicle.sim.truth()
            pos, vel, q, w = t.pos_ned_m, t.vel_ned_mps, t.quat_wxyz, t.omega_frd_rad_s
        else:
            n, e, _ = lg.ground_ned_m
            yaw = lg.ground_yaw_rad
            pos, vel = (n, e, 0.0), (0.0, 0.0, 0.0)
            q, w = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)), (0.0, 0.0, 0.0)
        return encode_hil_state(self._ep.mav, self.origin, pos, vel, q, w)

    async def run(self) -> None:
        await self._ep.open()
        loop = asyncio.get_running_loop()
        t_next = loop.time()
        try:
            while True:
                self._ep.send(self.message())
                self.sent += 1
                t_next = max(t_next + self.period_s, loop.time())
                await asyncio.sleep(t_next - loop.time())
        finally:
            self._ep.close()
