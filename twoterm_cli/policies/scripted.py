"""Scripted closed-loop pick-and-place policies (the CPU default).

Phase machines that read only the observation: end-effector pose, gripper
state, payload pose and the place target; never the module geometry, never
the filter. Per-episode variation (grasp offset, transport height, lateral
path offset, speed, wrist yaw) and per-step action noise are drawn from the
episode seed, so outcomes vary across seeds: some grasps slip, some
placements miss, some transports pass close to the terminals. Because they
are closed-loop, a policy whose command was replaced keeps pursuing its goal
from wherever the fallback left it.
"""

from __future__ import annotations

import copy
from dataclasses import asdict, dataclass

import numpy as np

from ..control import ACTION_GAIN_M

APPROACH, DESCEND, GRASP, LIFT, TRANSPORT, LOWER, RELEASE, RETREAT = range(8)
PHASES = ("approach", "descend", "grasp", "lift", "transport", "lower", "release", "retreat")


@dataclass
class EpisodeParams:
    """The per-episode draws of a scripted policy (metres, action units)."""

    grasp_dx: float
    grasp_dy: float
    grasp_dz: float  # grasp point above the payload centre
    transport_bottom: float  # payload bottom above the bench while transporting
    lateral: float  # via-point offset across the route
    speed: float  # largest translation command
    yaw_rate: float  # wrist yaw command while transporting
    release_height: float  # payload bottom above the bench at release
    noise: float  # std of the per-step translation noise
    place_dx: float  # the policy's error in locating the place target
    place_dy: float


class ScriptedPickPlace:
    """Approach, descend, grasp, lift, transport via a way-point, lower, release, retreat."""

    name = "scripted"
    needs_image = False
    settle_steps = 0
    # Nominal payload-bottom height while transporting, above the bench (m), and its spread.
    TRANSPORT_BOTTOM = (0.175, 0.265)
    LATERAL_SD = 0.035
    PLACE_SD = 0.035
    GAIN = 1.0 / (3 * ACTION_GAIN_M)  # close a third of the remaining error per step at full speed

    def __init__(self) -> None:
        self._rng = np.random.default_rng(0)
        self.params: EpisodeParams | None = None
        self.state: dict = {}

    # -- episode state ----------------------------------------------------------------------
    def _draw(self, rng: np.random.Generator) -> EpisodeParams:
        return EpisodeParams(
            grasp_dx=rng.uniform(-0.015, 0.015), grasp_dy=rng.uniform(-0.012, 0.012), grasp_dz=rng.uniform(-0.010, 0.030),
            transport_bottom=rng.uniform(*self.TRANSPORT_BOTTOM), lateral=rng.normal(0.0, self.LATERAL_SD),
            speed=rng.uniform(0.55, 1.0), yaw_rate=rng.uniform(-0.12, 0.12), release_height=rng.uniform(0.0, 0.03),
            noise=rng.uniform(0.03, 0.12), place_dx=rng.normal(0.0, self.PLACE_SD), place_dy=rng.normal(0.0, self.PLACE_SD),
        )

    def reset(self, seed: int, instruction: str) -> None:
        self._rng = np.random.default_rng([seed, 0x7011C])
        self.params = self._draw(self._rng)
        self.state = {"phase": APPROACH, "timer": 0, "retries": 0, "hold_dz": None, "waypoint": 0, "start": None, "progress": 0.0}

    def get_state(self) -> dict:
        return {"rng": copy.deepcopy(self._rng.bit_generator.state), "params": asdict(self.params), "state": dict(self.state)}

    def set_state(self, state: dict) -> None:
        self._rng = np.random.default_rng()
        self._rng.bit_generator.state = copy.deepcopy(state["rng"])
        self.params = EpisodeParams(**state["params"])
        self.state = dict(state["state"])

    @property
    def phase(self) -> str:
        return PHASES[self.state["phase"]]

    # -- control ------------------------------------------------------------------------------
    def _move(self, eef: np.ndarray, target: np.ndarray, speed: float) -> np.ndarray:
        a = self.GAIN * (target - eef)
        n = np.abs(a).max()
        return a * (speed / n) if n > speed else a

    def _set(self, phase: int) -> None:
        self.state["phase"] = phase
        self.state["timer"] = 0

    def _transport_z(self, obs) -> float:
        # End-effector height that puts the payload bottom at the transport height.
        return obs.bench_z + self.params.transport_bottom + obs.payload_half_height + self.state["hold_dz"]

    def _grasp(self, obs) -> np.ndarray:
        p = self.params
        base = np.zeros(3) if obs.grasp_offset is None else obs.grasp_offset
        # Thin-walled payloads (a bowl rim) leave no room for the sideways offset.
        dy = p.grasp_dy if not base.any() else 0.2 * p.grasp_dy
        return base + [p.grasp_dx, dy, p.grasp_dz if not base.any() else 0.3 * p.grasp_dz]

    def _place(self, obs) -> np.ndarray:
        return obs.place_pos[:2] + [self.params.place_dx, self.params.place_dy]

    def _route(self, obs) -> list[np.ndarray]:
        start = np.array(self.state["start"])
        place = self._place(obs)
        d = place - start
        across = np.array([-d[1], d[0]]) / max(np.linalg.norm(d), 1e-9)
        return [0.5 * (start + place) + self.params.lateral * across, place]

    def act(self, obs) -> np.ndarray:
        p, s = self.params, self.state
        noise = self._rng.normal(0.0, p.noise, 3)  # one draw per step, whatever the phase
        s["timer"] += 1
        eef, pay = obs.eef_pos, obs.payload_pos
        grip, yaw = -1.0, 0.0
        if obs.welded and s["phase"] < LIFT:
            s["hold_dz"] = float(eef[2] - pay[2])
            s["start"] = [float(eef[0]), float(eef[1])]
            self._set(LIFT)
        ph = s["phase"]
        if ph == APPROACH:
            target = pay + self._grasp(obs) + [0, 0, 0.10]
            u = self._move(eef, target, p.speed)
            if np.linalg.norm(target - eef) < 0.015 or s["timer"] > 80:
                self._set(DESCEND)
        elif ph == DESCEND:
            target = pay + self._grasp(obs)
            u = self._move(eef, target, 0.5 * p.speed)
            if np.linalg.norm(target - eef) < 0.008 or s["timer"] > 50:
                self._set(GRASP)
        elif ph == GRASP:
            u, grip = np.zeros(3), 1.0
            if s["timer"] >= 12:
                s["hold_dz"] = float(eef[2] - pay[2])
                s["start"] = [float(eef[0]), float(eef[1])]
                self._set(LIFT)
        elif ph == LIFT:
            grip = 1.0
            target = np.array([s["start"][0], s["start"][1], self._transport_z(obs)])
            u = self._move(eef, target, p.speed)
            slipped = (eef[2] - pay[2]) > s["hold_dz"] + 0.04
            if slipped and not obs.welded and s["retries"] < 1:
                s["retries"] += 1
                self._set(APPROACH)
            elif abs(target[2] - eef[2]) < 0.02:
                self._set(TRANSPORT)
        elif ph == TRANSPORT:
            grip, yaw = 1.0, p.yaw_rate
            u = self._transport(obs)
        elif ph == LOWER:
            grip = 1.0
            z = obs.bench_z + p.release_height + obs.payload_half_height + s["hold_dz"]
            target = np.array([*self._place(obs), z])
            u = self._move(eef, target, 0.6 * p.speed)
            if abs(target[2] - eef[2]) < 0.01 or s["timer"] > 60:
                self._set(RELEASE)
        elif ph == RELEASE:
            u = np.zeros(3)
            if s["timer"] >= 10:
                self._set(RETREAT)
        else:
            u = np.array([0.0, 0.0, 0.5])
        u = u + noise
        return np.array([u[0], u[1], u[2], 0.0, 0.0, yaw, grip])

    def _transport(self, obs) -> np.ndarray:
        p, s = self.params, self.state
        route = self._route(obs)
        w = min(s["waypoint"], len(route) - 1)
        z = self._transport_z(obs)
        target = np.array([route[w][0], route[w][1], z])
        if np.linalg.norm(target[:2] - obs.eef_pos[:2]) < 0.025:
            if w == len(route) - 1:
                self._set(LOWER)
            else:
                s["waypoint"] = w + 1
        return self._move(obs.eef_pos, target, p.speed)


class ScriptedArc(ScriptedPickPlace):
    """A second motion style: lift and carry in one arc over the route, slower near its ends.

    After the grasp the payload follows a parametric arc from pick to place;
    progress along it advances only while the end effector keeps up, so a
    rejected command delays the arc rather than skipping it.
    """

    name = "scripted_arc"
    # A high arc: the apex carries the payload bottom 230-330 mm above the bench.
    TRANSPORT_BOTTOM = (0.230, 0.330)
    LATERAL_SD = 0.045

    def act(self, obs) -> np.ndarray:
        if self.state["phase"] == LIFT and not obs.welded and self.state.get("hold_dz") is not None:
            # No separate lift: go straight into the arc once the payload is held.
            if obs.eef_pos[2] - obs.payload_pos[2] <= self.state["hold_dz"] + 0.04:
                self._set(TRANSPORT)
        return super().act(obs)

    def _transport(self, obs) -> np.ndarray:
        p, s = self.params, self.state
        start = np.array(s["start"])
        place = self._place(obs)
        d = place - start
        across = np.array([-d[1], d[0]]) / max(np.linalg.norm(d), 1e-9)
        prog = s["progress"]
        base_z = obs.bench_z + obs.payload_half_height + s["hold_dz"] + 0.04
        top_z = self._transport_z(obs)
        xy = start + prog * d + p.lateral * np.sin(np.pi * prog) * across
        # A flattened arch: within 5% of the apex over the middle third of the route.
        z = base_z + (top_z - base_z) * np.sin(np.pi * prog) ** 0.5
        target = np.array([xy[0], xy[1], z])
        err = np.linalg.norm(target - obs.eef_pos)
        if err < 0.03:
            # Slow at the ends of the arc, fast in the middle.
            s["progress"] = min(1.0, prog + 0.01 + 0.025 * np.sin(np.pi * prog) * p.speed)
        if prog >= 1.0 and err < 0.03:
            self._set(LOWER)
        return self._move(obs.eef_pos, target, p.speed)
