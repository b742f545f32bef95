"""Environment APIs over the simulator core (:class:`d2m2n.world.sim.World`): a PettingZoo
``ParallelEnv`` for the multi-robot task and a Gymnasium single-robot env.

Needs the ``envs`` extra (``pip install d2m2n[envs]``). Each robot observes:

- ``window``: its ``F × F`` field of view (uint8, 1 = occupied as observed, with the world's
  noise; cells outside the map read as occupied);
- ``position`` and ``goal``: ``(row, col)`` of itself and of its current goal.

Rewards: −0.01 per step, +1 for reaching a goal, −1 for moving into an obstacle. A robot
*terminates* when it has reached its last goal or crashed, and is *truncated* when it runs out of
steps on a leg (3 × L, docs/world.md). ``infos[agent]["neighbours"]`` lists the robots in
communication range at that step. Episodes come from the generator (``dataset``, ``size``) or, when
given, are drawn from ``scenarios``.
"""

from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from d2m2n.maps.generate import generate_scenarios
from d2m2n.world.scenarios import Scenarios
from d2m2n.world.sim import StepInput, World, WorldConfig

STEP_REWARD, GOAL_REWARD, CRASH_REWARD = -0.01, 1.0, -1.0


def _window(obs: np.ndarray, pos: np.ndarray, fov: int) -> np.ndarray:
    """The ``F × F`` view around ``pos`` of a full-map observation, outside the map = 1."""
    z = fov // 2
    padded = np.pad(obs, z, constant_values=1)  # (H + 2z, W + 2z)
    return padded[pos[0] : pos[0] + fov, pos[1] : pos[1] + fov].astype(np.uint8)


class _Episodes:
    """Where episodes come from: a scenario file or the generator."""

    def __init__(
        self, dataset: str, size: int, robots: int, goals: int, scenarios: Scenarios | None
    ) -> None:
        self.dataset, self.size, self.robots, self.goals = dataset, size, robots, goals
        self.scenarios = scenarios

    def draw(self, rng: np.random.Generator) -> Scenarios:
        if self.scenarios is not None:
            i = int(rng.integers(self.scenarios.episodes))
            s = self.scenarios
            return Scenarios(s.grids[i : i + 1], s.starts[i : i + 1], s.goals[i : i + 1], s.meta)
        return generate_scenarios(
            self.dataset, self.size, 1, self.robots, self.goals, seed=int(rng.integers(2**31))
        )


class MultiRobotNavEnv(ParallelEnv):
    """Decentralized multi-robot navigation on grid maps (PettingZoo parallel API)."""

    metadata = {"name": "d2m2n_multi_robot_nav_v0", "render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        dataset: str = "complex",
        size: int = 16,
        robots: int = 4,
        goals: int = 1,
        fov: int = 7,
        comm_range: int = 8,
        noise: float = 0.0,
        collisions: str = "ignore",
        scenarios: Scenarios | None = None,
        render_mode: str | None = None,
    ) -> None:
        self.cfg = WorldConfig(fov, comm_range, noise, collisions)
        self.cfg.check()
        if scenarios is not None:
            robots, goals = scenarios.robots, scenarios.goals_per_robot
            size = scenarios.grids.shape[1]
        self.source = _Episodes(dataset, size, robots, goals, scenarios)
        self.size = max(scenarios.grids.shape[1:]) if scenarios is not None else size
        self.possible_agents = [f"robot_{i}" for i in range(robots)]
        self.agents: list[str] = []
        self.render_mode = render_mode
        self._rng = np.random.default_rng()
        self.world: World | None = None
        f = self.cfg.fov
        self._obs_space = spaces.Dict(
            {
                "window": spaces.Box(0, 1, (f, f), np.uint8),
                "position": spaces.Box(0, self.size - 1, (2,), np.int64),
                "goal": spaces.Box(0, self.size - 1, (2,), np.int64),
            }
        )
        self._act_space = spaces.Discrete(8)

    def observation_space(self, agent: str) -> spaces.Dict:
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Discrete:
        return self._act_space

    def _obs(self, inp: StepInput, i: int) -> dict:
        return {
            "window": _window(inp.obs[0, i], inp.pos[0, i], self.cfg.fov),
            "position": inp.pos[0, i].astype(np.int64),
            "goal": inp.goal[0, i].astype(np.int64),
        }

    def _info(self, inp: StepInput, i: int) -> dict:
        return {
            "neighbours": [self.possible_agents[j] for j in np.flatnonzero(inp.neighbours[0, i])]
        }

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        sc = self.source.draw(self._rng)
        self.world = World(sc, self.cfg, seed=int(self._rng.integers(2**31)))
        self.agents = list(self.possible_agents)
        self._inp = self.world.observe()
        obs = {a: self._obs(self._inp, i) for i, a in enumerate(self.agents)}
        return obs, {a: self._info(self._inp, i) for i, a in enumerate(self.agents)}

    def step(self, actions: dict):
        idx = {a: i for i, a in enumerate(self.possible_agents)}
        a = np.zeros((1, len(self.possible_agents)), np.int64)
        for name, act in actions.items():
            a[0, idx[name]] = int(act)
        arrived, crashed, timed_out = self.world.step(a)
        done = self.world.status[0] != 0  # finished or failed
        if self.world.running:
            self._inp = self.world.observe()
        # once every robot is done there is no new observation: the last one stands, with the
        # robots' final positions
        view = self._inp
        obs, rew, term, trunc, info = {}, {}, {}, {}, {}
        for name in self.agents:
            i = idx[name]
            obs[name] = self._obs(view, i)
            obs[name]["position"] = self.world.pos[0, i].astype(np.int64)
            rew[name] = STEP_REWARD + GOAL_REWARD * arrived[0, i] + CRASH_REWARD * crashed[0, i]
            trunc[name] = bool(timed_out[0, i])
            term[name] = bool(done[i]) and not trunc[name]
            info[name] = self._info(view, i)
        self.agents = [n for n in self.agents if not (term[n] or trunc[n])]
        return obs, rew, term, trunc, info

    def render(self):
        if self.world is None:
            return None
        g = self.world.sc.grids[0]
        img = np.where(g[..., None] == 1, 60, 255).astype(np.uint8).repeat(3, -1)  # (H, W, 3)
        for i, p in enumerate(self.world.pos[0]):
            img[p[0], p[1]] = (200, 40 + 40 * i % 200, 40)
        return img

    def close(self) -> None:
        pass


class SingleRobotNavEnv(gymnasium.Env):
    """One robot, its field of view, a goal (Gymnasium API; ``d2m2n/SingleRobotNav-v0``)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        dataset: str = "complex",
        size: int = 16,
        goals: int = 1,
        fov: int = 7,
        noise: float = 0.0,
        scenarios: Scenarios | None = None,
        render_mode: str | None = None,
    ) -> None:
        self._multi = MultiRobotNavEnv(
            dataset, size, 1, goals, fov, 0, noise, scenarios=scenarios, render_mode=render_mode
        )
        self.observation_space = self._multi.observation_space("robot_0")
        self.action_space = self._multi.action_space("robot_0")
        self.render_mode = render_mode

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs, info = self._multi.reset(seed=int(self.np_random.integers(2**31)), options=options)
        return obs["robot_0"], info["robot_0"]

    def step(self, action):
        obs, rew, term, trunc, info = self._multi.step({"robot_0": int(action)})
        return (
            obs["robot_0"],
            float(rew["robot_0"]),
            term["robot_0"],
            trunc["robot_0"],
            info["robot_0"],
        )

    def render(self):
        return self._multi.render()


if "d2m2n/SingleRobotNav-v0" not in gymnasium.registry:
    gymnasium.register(id="d2m2n/SingleRobotNav-v0", entry_point="d2m2n.envs:SingleRobotNavEnv")
