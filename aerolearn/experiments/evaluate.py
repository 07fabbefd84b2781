"""Monte-Carlo evaluation of a policy (and the baselines) on the batched SITL.

``aerolearn evaluate POLICIES --n 1000`` flies the newest good policy of a store from N
seeded starts at once on :class:`sitl.batched.BatchedSim`: one policy forward for all
vehicles per tick, the daemon's own safety envelope per vehicle, the SITL's outcome rules.
The serial path (:class:`ScalarFleet`, one :class:`sitl.sim.Simulator` per start) runs the
same actors and envelope through the same loop; the two agree to rounding on the same
starts in calm air (``tests/aerolearn/experiments/test_evaluate.py``), and
``tools/bench_evaluate.py`` times one against the other.

What the actors see is the *truth* — pad relative to the vehicle in its heading frame, yaw,
height above the surface below, velocity, the pad's velocity — not the daemon's camera,
altitude filter and pad-velocity filter:
this measures the control law over many starts, not the sensing. The policy flies its
deterministic forward pass (dropout off) unless ``mc_samples`` asks for the MC-dropout mean.

``--scenario NAME`` flies one scenario of a suite instead, as ``aerolearn experiment
scenarios`` flies it — its SITL config, pad, payload, start ring, and the pad through the
camera model: :func:`aerolearn.experiments.scenario_run.evaluate_scenario` (that module
builds on this one, so the command body for it lives there).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np
from numpy.typing import NDArray

from aerolearn.control import BASELINES, ControlInput, LandingController
from aerolearn.core.types import LandingOutcome, StartPose, VehicleState, VelocityCommand
from aerolearn.daemon.envelope import EnvelopeConfig, apply_envelope
from aerolearn.learning.checkpoint import Checkpoint
from aerolearn.learning.features import (
    FeatureSpec,
    frame_offsets,
    pad_velocity_heading_matrix,
    state_matrix,
)
from aerolearn.learning.policy import Model
from sitl.batched import BatchedSim
from sitl.physics.plant import ARRAY
from sitl.sim import PadConfig, SimConfig, Simulator
from sitl.world.pad import surface_height

if TYPE_CHECKING:
    from aerolearn.daemon.settings import AppConfig

Arr = NDArray[np.float64]
SUCCESS_RADIUS_M = 0.15  # "landed well": on the pad and within 15 cm of its centre


@dataclass(frozen=True, slots=True)
class Observations:
    """What every vehicle's controller sees this tick, one row per vehicle."""

    t_s: float
    pad_rel_heading_m: Arr  # (N, 3) pad centre minus vehicle, heading frame
    yaw_rad: Arr  # (N,)
    altitude_m: Arr  # (N,) CG above the surface below
    pos_ned_m: Arr  # (N, 3)
    vel_ned_mps: Arr  # (N, 3)
    pad_vel_ned_mps: Arr | None = None  # (N, 2) the pad's world velocity (velocity features)


Actor = Callable[[Observations, float], Arr]  # observations, dt -> (N, 4) commands


class Fleet(Protocol):
    """N vehicles stepped together: the batched model or N scalar simulators."""

    @property
    def n(self) -> int: ...
    @property
    def done(self) -> NDArray[np.bool_]: ...
    def observe(self) -> Observations: ...
    def command(self, cmd: Arr) -> None: ...
    def step(self, dt_s: float) -> None: ...
    def outcomes(self) -> list[LandingOutcome | None]: ...


def _observations(t_s: float, state: Arr, yaw: Arr, rel: Arr,
                  pad: tuple[float, float, float, float],
                  pad_vel_ne_mps: tuple[float, float]) -> Observations:
    alt = -state[:, 2] - surface_height(ARRAY, state[:, 0], state[:, 1], pad)
    pad_vel = np.broadcast_to(np.asarray(pad_vel_ne_mps, np.float64), (state.shape[0], 2))
    return Observations(t_s, rel, yaw, alt, state[:, 0:3], state[:, 3:6], pad_vel)




class BatchedFleet:
    """The vectorised SITL behind the :class:`Fleet` interface."""

    def __init__(self, cfg: SimConfig, starts: Sequence[StartPose], seed: int, pad: PadConfig):
        self.sim = BatchedSim(cfg, n=len(starts))
        self.sim.reset(seed=seed, starts=starts, pad=pad)

    @property
    def n(self) -> int:
        return self.sim.n

    @property
    def done(self) -> NDArray[np.bool_]:
        return self.sim.done

    def observe(self) -> Observations:
        s = self.sim
        return _observations(s.t_s, s.state, s.yaw_rad, s.pad_rel_heading_m(), s.pad_surface,
                             s.pad_vel_ne_mps)

    def command(self, cmd: Arr) -> None:
        self.sim.set_velocity_setpoints(cmd)

    def step(self, dt_s: float) -> None:
        self.sim.step(dt_s)

    def outcomes(self) -> list[LandingOutcome | None]:
        return self.sim.outcomes()


class ScalarFleet:
    """One scalar :class:`Simulator` per start: the serial reference path."""

    def __init__(self, cfg: SimConfig, starts: Sequence[StartPose], seed: int, pad: PadConfig):
        self.sims = [Simulator(cfg) for _ in starts]
        for sim, start in zip(self.sims, starts, strict=True):
            sim.reset(seed=seed, start=start, pad=pad)

    @property
    def n(self) -> int:
        return len(self.sims)

    @property
    def done(self) -> NDArray[np.bool_]:
        return np.array([s.done for s in self.sims], dtype=bool)

    def observe(self) -> Observations:
        truths = [s.truth() for s in self.sims]
        return Observations(
            self.sims[0].t_s, np.array([t.pad_rel_heading_m for t in truths]),
            np.array([t.yaw_rad for t in truths]), np.array([t.altitude_m for t in truths]),
            np.array([t.pos_ned_m for t in truths]), np.array([t.vel_ned_mps for t in truths]),
            np.array([t.pad_vel_ned_mps[:2] for t in truths]))

    def command(self, cmd: Arr) -> None:
        for sim, row, done in zip(self.sims, cmd, self.done, strict=True):
            if not done:
                sim.set_velocity_setpoint(VelocityCommand(*(float(v) for v in row)))

    def step(self, dt_s: float) -> None:
        for sim in self.sims:
            if not sim.done:
                sim.step(dt_s)

    def outcomes(self) -> list[LandingOutcome | None]:
        return [s.outcome for s in self.sims]


def policy_inputs(obs: Observations, spec: FeatureSpec) -> Arr:
    """The daemon's state vector (:func:`aerolearn.learning.features.state_vector`), batched;
    the pad's velocity is the truth here, where the daemon has its camera-track estimate."""
    return state_matrix(obs.pad_rel_heading_m, obs.yaw_rad, obs.altitude_m, spec,
                        obs.vel_ned_mps, obs.pad_vel_ned_mps)


def command_offsets(obs: Observations, spec: FeatureSpec) -> Arr:
    """(N, 4) to add to the network's outputs (``[features] command_frame``): the pad's
    true velocity in each heading frame for a pad-frame policy, zeros otherwise."""
    if not spec.pad_frame or obs.pad_vel_ned_mps is None:
        return np.zeros((len(obs.yaw_rad), 4))
    return frame_offsets(spec, pad_velocity_heading_matrix(obs.pad_vel_ned_mps, obs.yaw_rad))


def policy_actor(model: Model, spec: FeatureSpec,
                 mean_fn: Callable[[Arr], Arr] | None = None) -> Actor:
    """All vehicles through one forward pass (``mean_fn``: e.g. an MC-dropout mean); a
    pad-frame policy's output plus the pad's (true) velocity (:func:`command_offsets`)."""
    forward = mean_fn or model.predict

    def act(obs: Observations, dt_s: float) -> Arr:
        out = np.asarray(forward(policy_inputs(obs, spec)), dtype=np.float64)
        return out + command_offsets(obs, spec)

    return act


def checkpoint_actor(ck: Checkpoint) -> Actor:
    """What the daemon flies for ``ck``: its deterministic forward pass, or for an ensemble
    checkpoint (``[policy] uncertainty = "ensemble"``) the mean of all its members."""
    if not ck.members:
        return policy_actor(ck.model, ck.spec)
    from aerolearn.learning.ensemble import EnsembleEstimator

    est = EnsembleEstimator(ck.ensemble, version=ck.version, pin=False, dtype=np.float64)
    return policy_actor(ck.model, ck.spec, lambda x: est.estimate_batch(x).mean)


def baseline_actor(factory: Callable[[], LandingController], n: int) -> Actor:
    """One controller per vehicle (they keep integrator state), called row by row."""
    ctrls = [factory() for _ in range(n)]
    for c in ctrls:
        c.reset()

    def act(obs: Observations, dt_s: float) -> Arr:
        out = np.empty((n, 4))
        cy, sy = np.cos(obs.yaw_rad), np.sin(obs.yaw_rad)
        v = obs.vel_ned_mps
        fwd, right = cy * v[:, 0] + sy * v[:, 1], -sy * v[:, 0] + cy * v[:, 1]
        for i, c in enumerate(ctrls):
            rel = obs.pad_rel_heading_m[i]
            ci = ControlInput((float(rel[0]), float(rel[1]), float(rel[2])),
                              float(obs.yaw_rad[i]), float(obs.altitude_m[i]),
                              (float(fwd[i]), float(right[i]), float(v[i, 2])))
            out[i] = c.act(ci, dt_s).as_tuple()
        return out

    return act


def enveloped_serial(cmd: Arr, obs: Observations, cfg: EnvelopeConfig) -> Arr:
    """The daemon's :func:`apply_envelope`, vehicle by vehicle (the reference for the below)."""
    out = np.empty_like(cmd)
    for i, row in enumerate(cmd):
        pos = (float(obs.pos_ned_m[i, 0]), float(obs.pos_ned_m[i, 1]), float(obs.pos_ned_m[i, 2]))
        vel = (float(obs.vel_ned_mps[i, 0]), float(obs.vel_ned_mps[i, 1]),
               float(obs.vel_ned_mps[i, 2]))
        vs = VehicleState(obs.t_s, pos, vel, float(obs.yaw_rad[i]), float(obs.altitude_m[i]))
        c, _ = apply_envelope(VelocityCommand(*(float(v) for v in row)), vs, cfg)
        out[i] = c.as_tuple()
    return out


def _ramp(d: Arr, margin: float) -> Arr:
    return np.clip(d / margin, 0.0, 1.0)


def enveloped(cmd: Arr, obs: Observations, cfg: EnvelopeConfig) -> Arr:
    """:func:`apply_envelope` over all rows at once (finite poses; NaN rows → HOLD).

    Mirrors the scalar function step by step; ``test_evaluate.py`` checks it equals
    :func:`enveloped_serial` on random and edge-case rows.
    """
    c = np.asarray(cmd, dtype=np.float64)
    bad = np.asarray(~np.isfinite(c).all(axis=1), dtype=bool)
    c = np.where(bad[:, None], 0.0, c)
    f, r = c[:, 0], c[:, 1]
    vmax = cfg.max_horizontal_mps
    speed = np.hypot(f, r)
    k = np.where(speed > vmax, vmax / np.maximum(speed, 1e-300), 1.0)
    f, r = f * k, r * k
    north = obs.pos_ned_m[:, 0] - cfg.home_north_m
    east = obs.pos_ned_m[:, 1] - cfg.home_east_m
    co, si = np.cos(obs.yaw_rad), np.sin(obs.yaw_rad)
    vn, ve = f * co - r * si, f * si + r * co
    half, margin = cfg.geofence_half_m, cfg.fence_margin_m

    def axis(v: Arr, off: Arr) -> Arr:
        v = np.minimum(v, vmax * _ramp(half - off, margin))
        return np.maximum(v, -vmax * _ramp(half + off, margin))

    vn2, ve2 = axis(vn, north), axis(ve, east)
    fenced = (vn2 != vn) | (ve2 != ve)
    f2, r2 = vn2 * co + ve2 * si, -vn2 * si + ve2 * co
    k2 = np.minimum(1.0, vmax / np.maximum(np.hypot(f2, r2), 1e-300))
    f, r = np.where(fenced, f2 * k2, f), np.where(fenced, r2 * k2, r)
    alt = obs.altitude_m
    known = np.isfinite(alt)
    alt0 = np.where(known, alt, 0.0)
    up = np.where(known, cfg.max_up_mps * _ramp(cfg.ceiling_m - alt0, cfg.ceiling_margin_m),
                  cfg.max_up_mps)
    near = _ramp(alt0, cfg.slow_descent_alt_m)
    down = np.where(known, cfg.landing_descent_mps
                    + (cfg.max_down_mps - cfg.landing_descent_mps) * near,
                    cfg.landing_descent_mps)
    outside = np.maximum(np.abs(north), np.abs(east)) > half
    if not cfg.descend_outside_fence:
        down = np.where(outside, 0.0, down)
    d = np.maximum(-up, np.minimum(down, c[:, 2]))
    y = np.clip(c[:, 3], -cfg.max_yaw_rate_rad_s, cfg.max_yaw_rate_rad_s)
    out = np.stack([f, r, d, y], axis=1)
    out[bad] = 0.0
    return out


def fly(fleet: Fleet, actor: Actor, envelope: EnvelopeConfig, *, tick_hz: float = 50.0,
        max_ticks: int = 1_000_000) -> list[LandingOutcome | None]:
    """Tick every vehicle until all are done (the SITL ends each at touchdown or timeout)."""
    dt = 1.0 / tick_hz
    for _ in range(max_ticks):
        if fleet.done.all():
            break
        obs = fleet.observe()
        fleet.command(enveloped(actor(obs, dt), obs, envelope))
        fleet.step(dt)
    return fleet.outcomes()


@dataclass(frozen=True, slots=True)
class Summary:
    """One controller's outcomes over N starts (r statistics over pad landings, in cm)."""

    name: str
    n: int
    on_pad: int
    success: int  # on the pad and r <= SUCCESS_RADIUS_M
    mean_r_cm: float
    std_r_cm: float
    touchdown_mps: float
    time_to_land_s: float
    reasons: dict[str, int]
    wall_s: float

    def row(self) -> str:
        reasons = ", ".join(f"{k} {v}" for k, v in sorted(self.reasons.items()))
        return (f"| {self.name} | {self.n} | {self.on_pad / self.n:.0%} | "
                f"{self.success / self.n:.0%} | {self.mean_r_cm:.1f} / {self.std_r_cm:.1f} | "
                f"{self.touchdown_mps:.2f} | {self.time_to_land_s:.1f} | {reasons} | "
                f"{self.wall_s:.1f} |")


HEADER = ("| controller | n | on pad | r ≤ 15 cm | μ / σ r (cm) | touchdown (m/s) | "
          "time to land (s) | endings | wall (s) |\n|---|---|---|---|---|---|---|---|---|")


def summarise(name: str, outcomes: Sequence[LandingOutcome | None], wall_s: float) -> Summary:
    pad = [o for o in outcomes if o is not None and o.landed and o.on_pad]
    r = np.array([o.r_m for o in pad]) * 100.0
    reasons: dict[str, int] = {}
    for o in outcomes:
        key = "flying" if o is None else (o.reason or "?")
        reasons[key] = reasons.get(key, 0) + 1
    nan = math.nan
    return Summary(
        name, len(outcomes), len(pad), int(np.sum(r <= SUCCESS_RADIUS_M * 100.0)),
        float(r.mean()) if len(r) else nan, float(r.std()) if len(r) else nan,
        float(np.mean([o.touchdown_speed_mps for o in pad])) if pad else nan,
        float(np.mean([o.duration_s for o in pad])) if pad else nan, reasons, wall_s)


def evaluate(actors: dict[str, Callable[[int], Actor]], cfg: SimConfig,
             starts: Sequence[StartPose], *, seed: int, pad: PadConfig,
             envelope: EnvelopeConfig, tick_hz: float = 50.0,
             fleet: type[BatchedFleet] | type[ScalarFleet] = BatchedFleet) -> list[Summary]:
    """Each named actor (built for N vehicles) flown from every start; one summary each."""
    out = []
    for name, make in actors.items():
        t0 = time.perf_counter()
        outcomes = fly(fleet(cfg, starts, seed, pad), make(len(starts)), envelope,
                       tick_hz=tick_hz)
        out.append(summarise(name, outcomes, time.perf_counter() - t0))
    return out


def baseline_actors(names: Sequence[str]) -> dict[str, Callable[[int], Actor]]:
    """Actor factories for the named classical baselines (``pid``, ``lqr``, ``mrac``)."""

    def maker(factory: Callable[[], LandingController]) -> Callable[[int], Actor]:
        return lambda n: baseline_actor(factory, n)

    return {name: maker(BASELINES[name]) for name in names}


def check_options(n: int, baselines: Sequence[str]) -> None:
    """``aerolearn evaluate``'s ``--n`` and ``--baselines``, checked before anything loads."""
    from aerolearn.core.errors import ConfigError

    if n < 1:
        raise ConfigError("--n", f"got {n}; must be >= 1", value=n)
    unknown = sorted(set(baselines) - set(BASELINES))
    if unknown:
        raise ConfigError("--baselines", f"unknown {unknown}; choose from {sorted(BASELINES)}")


def store_actors(policies: str, cfg: AppConfig, baselines: Sequence[str]
                 ) -> dict[str, Callable[[int], Actor]]:
    """The newest good policy of the store (``policy vN``), then the named baselines."""
    from aerolearn.core.errors import AerolearnError
    from aerolearn.learning.checkpoint import PolicyStore

    scan = PolicyStore(policies, cfg.policy, cfg.features).latest_good()
    if scan.checkpoint is None:
        why = "; ".join(f"v{r.version}: {r.reason}" for r in scan.refused) or "no versions"
        raise AerolearnError(f"{policies}: no policy that loads ({why})")
    ck = scan.checkpoint

    def make_policy(_n: int) -> Actor:
        return checkpoint_actor(ck)

    actors: dict[str, Callable[[int], Actor]] = {f"policy v{ck.version}": make_policy}
    actors.update(baseline_actors(baselines))
    return actors


def cmd_evaluate(policies: str, config: str, *, n: int, seed: int, pad_motion: str,
                 baselines: Sequence[str], serial: bool = False) -> int:
    """``aerolearn evaluate``: the table of :func:`evaluate` for the newest good policy
    (with ``--scenario``: :func:`aerolearn.experiments.scenario_run.cmd_evaluate_scenario`)."""
    from aerolearn.daemon.settings import load_settings
    from sitl.world.starts import ring_starts

    check_options(n, baselines)
    cfg = load_settings(config)
    sim_cfg = getattr(cfg.link, "sim", None) or SimConfig()
    actors = store_actors(policies, cfg, baselines)
    speed = 0.0 if pad_motion == "static" else cfg.session.moving_speed_mps
    pad = PadConfig(motion="static") if pad_motion == "static" else PadConfig(
        motion="line", speed_mps=speed)
    starts = ring_starts(seed, n)
    fleet = ScalarFleet if serial else BatchedFleet
    print(f"aerolearn evaluate: {n} starts (seed {seed}), {pad_motion} pad, "
          f"{'serial' if serial else 'batched'} SITL", flush=True)
    print(HEADER)
    for s in evaluate(actors, sim_cfg, starts, seed=seed, pad=pad, envelope=cfg.envelope,
                      tick_hz=cfg.run.tick_hz, fleet=fleet):
        print(s.row(), flush=True)
    return 0
