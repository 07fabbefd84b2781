"""The SITL vectorised over a leading vehicle axis: N vehicles, one numpy step.

Same equations as the scalar :class:`sitl.sim.Simulator` — the functions of sitl.physics.dynamics,
sitl.physics.aero and sitl.inner_loop are called with (N,) arrays and the ``ARRAY`` ops instead of
floats and ``SCALAR`` — so with wind noise off the two give the same trajectories (guarded
by tests/sitl/test_batched.py). For batched evaluation of controllers and policies:
truth-state outputs only (no sensor models), one command mode and one payload for all
vehicles, one pad shared by all, per-vehicle start, wind direction and gusts.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from aerolearn.core.types import LandingOutcome, StartPose
from sitl.inner_loop import attitude_command, make_gains, rate_loop, velocity_loop
from sitl.physics.dynamics import (
    lowest_foot_height,
    make_plant,
    pad_side_impact,
    rotation,
    step,
    trimmed_hover,
    yaw_of,
)
from sitl.physics.params import load_vehicle, resolve_path
from sitl.physics.plant import ARRAY, GRAVITY_MPS2
from sitl.physics.wind import gust_coeffs, gust_step, initial_gust, mean_wind_ned
from sitl.sim import SimConfig, check_step
from sitl.world.pad import PadConfig, PadTrack, landing_outcome

REASONS = ("", "touchdown", "crash", "geofence", "timeout",
           "pad_side_collision")  # index = reason code


def clamp_velocity_array(cfg: Any, cmd: np.ndarray) -> tuple[np.ndarray, ...]:
    """Vectorised :func:`sitl.inner_loop.clamp_velocity` of an (N, 4) command array."""
    c = np.where(np.isfinite(cmd), cmd, 0.0).astype(float)
    h = np.hypot(c[:, 0], c[:, 1])
    k = np.where(h > cfg.max_speed_xy_mps, cfg.max_speed_xy_mps / np.maximum(h, 1e-12), 1.0)
    return (c[:, 0] * k, c[:, 1] * k,
            np.clip(c[:, 2], -cfg.max_speed_up_mps, cfg.max_speed_down_mps),
            np.clip(c[:, 3], -cfg.max_yaw_rate_rad_s, cfg.max_yaw_rate_rad_s))


class BatchedSim:
    """N independent vehicles over one pad, stepped together."""

    def __init__(self, cfg: SimConfig | None = None, n: int = 1) -> None:
        self.cfg = cfg or SimConfig()
        self.n = int(n)
        self.vehicle = load_vehicle(resolve_path(self.cfg.vehicle_file))
        self._h = 1.0 / self.cfg.physics_hz
        self._gains = make_gains(self.cfg.inner_loop, self.vehicle)
        self._div = (self.cfg.divider(self.cfg.inner_loop.velocity_loop_hz),
                     self.cfg.divider(self.cfg.inner_loop.rate_loop_hz),
                     self.cfg.divider(self.cfg.wind.update_hz))
        self._gust_c = gust_coeffs(self.cfg.wind, self._div[2] * self._h)
        self.reset(seed=0, starts=[StartPose(0.0, 0.0, 1.0)] * self.n)

    def set_payload(self, mass_delta_kg: float, cg_offset_frd_m: tuple[float, float, float]
                    ) -> None:
        """Payload change for every vehicle (as :meth:`Simulator.set_payload`)."""
        self._plant = make_plant(self.vehicle, self._h, mass_delta_kg, cg_offset_frd_m,
                                 self.cfg.ground_effect, self.cfg.ground_effect_gain)

    def reset(self, *, seed: int, starts: Sequence[StartPose], pad: PadConfig | None = None,
              payload: tuple[float, tuple[float, float, float]] | None = None) -> None:
        """All vehicles in trimmed hover at their starts; n starts.

        ``payload`` (mass change kg, CG offset FRD m): the vehicle starts settled under it —
        rotors trimmed for the true mass and the inner loop's vertical integrator holding
        the extra thrust, as after a while of hovering with it (the CG offset's torque is
        left to the rate loop). Default: nominal. :meth:`set_payload` after ``reset`` is a
        payload added at the start instead (the inner loop still expects the nominal mass).
        """
        if len(starts) != self.n:
            raise ValueError(f"need {self.n} starts, got {len(starts)}")
        self.set_payload(*(payload or (0.0, (0.0, 0.0, 0.0))))
        self._pad_cfg = pad or self.cfg.pad
        self._track = PadTrack(self._pad_cfg)
        self._pad_ne = self._track.state(0.0)
        self._padt = self._pad_tuple()
        self._rng = np.random.default_rng(seed).spawn(1)[0]
        means = np.array([mean_wind_ned(self.cfg.wind, self._rng) for _ in range(self.n)])
        self._wind_mean = tuple(means[:, i] for i in range(3))
        self._gust = initial_gust(self.cfg.wind, self._rng.standard_normal((3, self.n)))
        self._wind = tuple(m + g for m, g in zip(self._wind_mean, self._gust, strict=True))
        trims = [trimmed_hover(self._plant, p.north_m, p.east_m, p.altitude_m, p.yaw_rad,
                               self._padt) for p in starts]
        self._s: tuple[Any, ...] = tuple(np.array([t[0][i] for t in trims]) for i in range(17))
        self._wc: tuple[Any, ...] = tuple(np.array([t[1][i] for t in trims]) for i in range(4))
        ratio = np.array([t[2] for t in trims])
        mass_ratio = self._plant.mass_kg / self._gains.mass_kg  # true / the inner loop's
        self._hover_id = GRAVITY_MPS2 * (1.0 - mass_ratio / ratio)
        z = np.zeros(self.n)
        self._integ = (z, z, self._hover_id, np.array([p.yaw_rad for p in starts], float), z)
        self._att = (*self._s[6:10], self._plant.mass_kg * GRAVITY_MPS2 / ratio, z,
                     self.cfg.inner_loop.att_yaw_p)
        self._rl = (z, z, z, z, z, z)
        self._mode = "velocity"
        self._sp: tuple[Any, ...] = (z, z, z, z)
        self._k, self._t_req = 0, 0.0
        self.reason_code = np.zeros(self.n, dtype=np.int8)
        self._end = np.full((self.n, 4), np.nan)  # rel north, rel east, speed, duration
        self._carry = np.full((self.n, 2), np.nan)

    # ---- commands ---------------------------------------------------------------------
    def set_velocity_setpoints(self, cmd: np.ndarray) -> None:
        """(N, 4) body-velocity commands: forward, right, down (m/s), yaw rate (rad/s)."""
        if self._mode != "velocity":
            yaw = yaw_of(ARRAY, *self._s[6:10])
            self._integ = (self._integ[0] * 0, self._integ[1] * 0, self._hover_id, yaw,
                           np.array(self._s[12], dtype=float))
        self._mode = "velocity"
        self._sp = clamp_velocity_array(self.cfg.inner_loop, np.asarray(cmd, float))

    def set_attitude_setpoints(self, cmd: np.ndarray) -> None:
        """(N, 4) attitude commands: roll, pitch (rad), yaw rate (rad/s), throttle 0..1."""
        c = np.where(np.isfinite(cmd), np.asarray(cmd, float), 0.0)
        il = self.cfg.inner_loop
        lim = il.max_tilt_rad
        self._mode = "attitude"
        self._sp = (np.clip(c[:, 0], -lim, lim), np.clip(c[:, 1], -lim, lim),
                    np.clip(c[:, 2], -il.max_yaw_rate_rad_s, il.max_yaw_rate_rad_s),
                    np.clip(c[:, 3], 0.0, 1.0))

    # ---- stepping ---------------------------------------------------------------------
    def step(self, dt_s: float) -> None:
        """Advance every vehicle by ``dt_s`` in whole physics steps; finished ones stay put.

        ``dt_s`` is checked as :meth:`Simulator.step` does, before any state changes.
        """
        t_req = self._t_req + check_step(dt_s)
        target = int(t_req * self.cfg.physics_hz + 1e-6)
        self._t_req = t_req
        while self._k < target and not self.done.all():
            self._one_step()
        if self._k < target:  # all finished: the clock and the pad go on
            self._k = target
            self._pad_ne = self._track.state(target * self._h)
            self._padt = self._pad_tuple()
            self._s = self._ride(self._s)

    def _one_step(self) -> None:
        ops, g, k, (dv, dr, dw) = ARRAY, self._gains, self._k, self._div
        s = self._s
        if k % dv == 0:
            if self._mode == "velocity":
                yaw = yaw_of(ops, s[6], s[7], s[8], s[9])
                self._att, self._integ = velocity_loop(ops, g, s, yaw, self._sp, self._integ,
                                                       dv * self._h)
            else:
                self._att = attitude_command(ops, g, yaw_of(ops, *s[6:10]), self._sp)
        if k % dr == 0:
            self._wc, self._rl = rate_loop(ops, g, s, self._att, self._rl, dr * self._h)
        if k % dw == 0:
            self._gust = gust_step(self._gust_c, self._gust,
                                   self._rng.standard_normal((3, self.n)))
            self._wind = tuple(m + g_ for m, g_ in zip(self._wind_mean, self._gust,
                                                        strict=True))
        wc = self._wc
        new = step(ops, self._plant, s, (wc[0], wc[1], wc[2], wc[3]), self._wind, self._padt)
        self._k = k = k + 1
        if self._track.moving:
            self._pad_ne = self._track.state(k * self._h)
            self._padt = self._pad_tuple()
        done = self.reason_code != 0
        if done.any():
            new = tuple(np.where(done, a, b) for a, b in zip(s, new, strict=True))
            new = self._ride(new)
        self._s = new
        self._check(k * self._h, done, s)

    def _ride(self, s: tuple[Any, ...]) -> tuple[Any, ...]:
        """Vehicles landed on the pad move with it."""
        c = ~np.isnan(self._carry[:, 0])
        if not c.any():
            return s
        pn, pe, vn, ve = self._pad_ne
        return (np.where(c, pn + self._carry[:, 0], s[0]), np.where(c, pe + self._carry[:, 1],
                s[1]), s[2], np.where(c, vn, s[3]), np.where(c, ve, s[4]), *s[5:])

    def _check(self, t: float, was_done: np.ndarray, prev: tuple[Any, ...]) -> None:
        """Classify vehicles whose episode ends at this step (same rules as the scalar SITL)."""
        s, cfg = self._s, self.cfg
        tilt = 1.0 - 2.0 * (s[7] * s[7] + s[8] * s[8]) < math.cos(cfg.crash_tilt_rad)
        foot = lowest_foot_height(ARRAY, self._plant, s, rotation(*s[6:10]), self._padt) <= 0.0
        fence = ((np.abs(s[0]) > cfg.geofence_half_m) | (np.abs(s[1]) > cfg.geofence_half_m)
                 | (-s[2] > cfg.ceiling_m))
        code = np.select([tilt, foot, fence], [2, 1, 3], 4 if t >= cfg.max_episode_s - 1e-9
                         else 0).astype(np.int8)
        new = (code != 0) & ~was_done
        if new.any():
            side = pad_side_impact(ARRAY, self._plant, s, prev, self._padt)
            code = np.where((code == 1) & side, 5, code).astype(np.int8)
            self._finish(np.flatnonzero(new), code, t)

    def _finish(self, idx: np.ndarray, code: np.ndarray, t: float) -> None:
        pn, pe, pvn, pve = self._pad_ne
        s = [np.array(a, dtype=float, copy=True) for a in self._s]
        half = 0.5 * self._pad_cfg.size_m
        rn, re = s[0][idx] - pn, s[1][idx] - pe
        over = (np.abs(rn) <= half) & (np.abs(re) <= half)
        svn, sve = np.where(over, pvn, 0.0), np.where(over, pve, 0.0)
        speed = np.sqrt((s[3][idx] - svn) ** 2 + (s[4][idx] - sve) ** 2 + s[5][idx] ** 2)
        c = code[idx]
        c = np.where((c == 1) & (speed > self.cfg.crash_speed_mps), 2, c).astype(np.int8)
        speed = np.where((c == 3) | (c == 4), np.nan, speed)
        self.reason_code[idx] = c
        self._end[idx] = np.stack([rn, re, speed, np.full(len(idx), t)], axis=1)
        landed = c == 1  # stopped by a surface: at rest, a landed one at its surface's speed
        stop = landed | (c == 2) | (c == 5)  # sitl.sim.STOPPED
        si = idx[stop]
        s[3][si] = np.where(landed[stop], svn[stop], 0.0)
        s[4][si] = np.where(landed[stop], sve[stop], 0.0)
        for j in (5, 10, 11, 12):
            s[j][si] = 0.0
        carried = idx[landed & over]
        self._carry[carried] = np.stack([rn[landed & over], re[landed & over]], axis=1)
        self._s = tuple(s)

    def _pad_tuple(self) -> tuple[float, float, float, float]:
        return (self._pad_ne[0], self._pad_ne[1], 0.5 * self._pad_cfg.size_m,
                self._pad_cfg.height_m)

    # ---- outputs ----------------------------------------------------------------------
    @property
    def pad_surface(self) -> tuple[float, float, float, float]:
        """The pad now: (north, east, half size, top height), as ``surface_height`` takes it."""
        return self._padt

    @property
    def pad_vel_ne_mps(self) -> tuple[float, float]:
        """The pad's world velocity now (north, east), as the scalar truth's pad_vel_ned_mps."""
        return (self._pad_ne[2], self._pad_ne[3])

    @property
    def t_s(self) -> float:
        return self._k * self._h

    @property
    def done(self) -> np.ndarray:
        out: np.ndarray = self.reason_code != 0
        return out

    @property
    def state(self) -> np.ndarray:
        """(N, 17) state: pos NED, vel NED, quat wxyz, body rates, rotor speeds."""
        out: np.ndarray = np.stack([np.broadcast_to(a, (self.n,)) for a in self._s], axis=1)
        return out

    @property
    def yaw_rad(self) -> np.ndarray:
        return np.asarray(yaw_of(ARRAY, *self._s[6:10]))

    def pad_rel_heading_m(self) -> np.ndarray:
        """(N, 3) pad centre minus vehicle in each vehicle's heading frame."""
        s, yaw = self._s, self.yaw_rad
        dn, de = self._pad_ne[0] - s[0], self._pad_ne[1] - s[1]
        dd = -self._pad_cfg.height_m - s[2]
        c, sn = np.cos(yaw), np.sin(yaw)
        return np.stack([c * dn + sn * de, -sn * dn + c * de, dd], axis=1)

    def outcomes(self) -> list[LandingOutcome | None]:
        """Per vehicle: its outcome, or None while it is still flying."""
        out: list[LandingOutcome | None] = []
        for code, (rn, re, speed, t) in zip(self.reason_code, self._end, strict=True):
            out.append(None if code == 0 else landing_outcome(
                self._pad_cfg, REASONS[code], (float(rn), float(re)), float(speed), float(t)))
        return out
