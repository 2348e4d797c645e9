"""PettingZoo ``ParallelEnv`` wrapper of :class:`mcqr_env.UavEnv`.

========================  ===========================================================
Agents                    ``uav_0`` … ``uav_{I-1}`` (paper: 2)
Action space              ``Discrete(5 * (devices + 1))``: device ``a // 5`` (``devices``
                          = none), move ``a % 5`` in {hover, +x, -x, +y, -y}
Observation space         ``Box((x, y, A_1..A_D), float32)``: own cell in ``[0, grid-1]``,
                          AoIs in ``[1, aoi_max]``
State space               ``Box((x_1, y_1, …, x_I, y_I, A_1..A_D), float32)``
Reward                    shared: ``-(λ·Σ power + penalties) - Σ_d δ_d A_d``
Episode end               ``truncated`` after ``episode_len`` steps (no terminal states)
========================  ===========================================================

Each agent's ``info`` holds that UAV's ``power_w`` (W, without λ), ``in_risk``,
``penalty``, ``served`` (device or -1), ``lost`` and the shared ``aoi_mean``.
"""

from __future__ import annotations

from typing import Any, Dict, List, Optional, Tuple

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv  # type: ignore[import-untyped]

from mcqr_env._native import ActionError, EnvConfig, Task, UavEnv

AgentID = str
_Obs = np.ndarray


class UavParallelEnv(ParallelEnv):  # type: ignore[misc]
    """The UAV network as a PettingZoo ``ParallelEnv`` (see the module docstring)."""

    metadata: Dict[str, Any] = {
        "name": "mcqr_uav_v0",
        "render_modes": ["ansi"],
        "is_parallelizable": True,
    }

    def __init__(
        self,
        task: Optional[Task] = None,
        config: Optional[EnvConfig] = None,
        seed: int = 0,
        render_mode: Optional[str] = None,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'ansi', got {render_mode!r}")
        self.render_mode = render_mode
        self.env = UavEnv(task, config, seed)
        cfg = self.env.config
        self.possible_agents: List[AgentID] = list(self.env.agents)
        self.agents: List[AgentID] = []
        d = cfg.devices
        low = np.array([0, 0] + [1] * d, dtype=np.float32)
        high = np.array([cfg.grid - 1] * 2 + [cfg.aoi_max] * d, dtype=np.float32)
        self.observation_spaces: Dict[AgentID, spaces.Box] = {
            a: spaces.Box(low=low, high=high, dtype=np.float32) for a in self.possible_agents
        }
        self.action_spaces: Dict[AgentID, spaces.Discrete] = {
            a: spaces.Discrete(cfg.num_actions) for a in self.possible_agents
        }
        n = len(self.possible_agents)
        self.state_space = spaces.Box(
            low=np.array([0] * (2 * n) + [1] * d, dtype=np.float32),
            high=np.array([cfg.grid - 1] * (2 * n) + [cfg.aoi_max] * d, dtype=np.float32),
            dtype=np.float32,
        )
        self._index = {a: i for i, a in enumerate(self.possible_agents)}

    def _agent(self, agent: AgentID) -> AgentID:
        if agent not in self._index:
            raise ActionError(f"`agent` = {agent!r:.80}; allowed: one of {self.possible_agents}")
        return agent

    def observation_space(self, agent: AgentID) -> spaces.Box:
        return self.observation_spaces[self._agent(agent)]

    def action_space(self, agent: AgentID) -> spaces.Discrete:
        return self.action_spaces[self._agent(agent)]

    def reset(
        self, seed: Optional[int] = None, options: Optional[Dict[str, Any]] = None
    ) -> Tuple[Dict[AgentID, _Obs], Dict[AgentID, Dict[str, Any]]]:
        """Starts an episode. ``seed`` reseeds the env; without it the env continues its
        own random stream (deterministic given the constructor's seed)."""
        obs, _ = self.env.reset(seed=seed)
        self.agents = list(self.possible_agents)
        return (
            {a: obs[i] for i, a in enumerate(self.agents)},
            {a: {} for a in self.agents},
        )

    def step(self, actions: Dict[AgentID, Any]) -> Tuple[
        Dict[AgentID, _Obs],
        Dict[AgentID, float],
        Dict[AgentID, bool],
        Dict[AgentID, bool],
        Dict[AgentID, Dict[str, Any]],
    ]:
        if not self.agents:
            raise ActionError("the episode is over (no live agents); call reset() first")
        if not isinstance(actions, dict):
            raise ActionError(f"`actions` = {actions!r:.80}; allowed: a dict of one action per live agent {self.agents}")
        missing = [a for a in self.agents if a not in actions]
        extra = [a for a in actions if a not in self._index]
        if missing or extra:
            raise ActionError(
                f"actions must have one entry per live agent {self.agents}; "
                f"missing {missing}, unknown {extra}"
            )
        obs, reward, terminated, truncated, info = self.env.step(
            [actions[a] for a in self.possible_agents]
        )
        agents = self.agents
        power, in_risk, penalty = info.power_w, info.in_risk, info.penalty
        served, lost, aoi = info.served, info.lost, info.aoi_mean
        infos = {
            a: {
                "power_w": float(power[i]),
                "in_risk": bool(in_risk[i]),
                "penalty": bool(penalty[i]),
                "served": int(served[i]),
                "lost": bool(lost[i]),
                "aoi_mean": aoi,
            }
            for i, a in enumerate(agents)
        }
        out = (
            {a: obs[i] for i, a in enumerate(agents)},
            {a: reward for a in agents},
            {a: terminated for a in agents},
            {a: truncated for a in agents},
            infos,
        )
        if terminated or truncated:
            self.agents = []
        return out

    def state(self) -> np.ndarray:
        """Global state ``(x_1, y_1, …, x_I, y_I, A_1..A_D)`` float32 (for CTDE)."""
        return self.env.state()

    def render(self) -> Optional[str]:
        """With ``render_mode="ansi"``: the grid as text (``U`` UAV, ``D`` device,
        ``#`` risk region, ``.`` free; row y = grid-1 on top)."""
        if self.render_mode != "ansi":
            return None
        cfg, task = self.env.config, self.env.task
        g = cfg.grid
        rows = [["."] * g for _ in range(g)]
        i0, j0 = task.risk_origin
        for x in range(i0, i0 + cfg.risk_w):
            for y in range(j0, j0 + cfg.risk_h):
                rows[y][x] = "#"
        for x, y in task.devices:
            rows[y][x] = "D"
        for x, y in self.env.uav_cells:
            rows[y][x] = "U"
        aoi = " ".join(str(a) for a in self.env.aoi)
        return "\n".join("".join(r) for r in reversed(rows)) + f"\nt={self.env.t} AoI: {aoi}\n"

    def close(self) -> None:
        pass


def parallel_env(
    task: Optional[Task] = None,
    config: Optional[EnvConfig] = None,
    seed: int = 0,
    render_mode: Optional[str] = None,
) -> UavParallelEnv:
    """A PettingZoo ``ParallelEnv`` of the UAV network for ``task`` (default: drawn from
    ``seed``) under ``config`` (default: the paper preset)."""
    return UavParallelEnv(task=task, config=config, seed=seed, render_mode=render_mode)
