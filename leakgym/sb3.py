"""stable-baselines3 ``VecEnv`` adapter: SB3 algorithms driving the batched inspection core.

SB3 cannot use a Gymnasium ``VectorEnv``, and a ``DummyVecEnv`` of single envs steps them
one by one in Python. :class:`PipeInspectionSB3VecEnv` steps all robots in one call of
:class:`~leakgym.envs.core.InspectionCore` and follows SB3's ``VecEnv`` contract: finished
sub-envs reset within the same step, their info carries ``terminal_observation`` and
``TimeLimit.truncated`` (``truncated and not terminated``), and an ``episode`` entry
(``r``, ``l``, ``t``) as SB3's ``Monitor`` writes it.
"""

from __future__ import annotations

import time
from typing import Any, Sequence

import numpy as np
from gymnasium.utils import seeding
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from .envs.build import build_env_parts
from .envs.core import ALARM_KEYS, InspectionCore
from .envs.pipe_inspection import check_seed
from .envs.render import render_frame


class PipeInspectionSB3VecEnv(VecEnv):
    """``num_envs`` pipe inspections as one SB3 ``VecEnv``.

    Parameters
    ----------
    num_envs : int
    config, detector, **sections
        As for :class:`~leakgym.envs.PipeInspectionEnv`.
    render_mode : {None, "rgb_array"}
    seed : int, optional
        Seeds sub-env ``i`` with ``seed + i`` at the first reset (or call ``seed()``).

    Notes
    -----
    Per-step infos of running sub-envs are empty dicts (building N dicts of every field
    each step would cost more than the physics); the info of a finishing step holds every
    field of the single env's info for that step, plus the SB3 keys above.
    """

    def __init__(
        self,
        num_envs: int = 1,
        config: Any = None,
        detector: Any = None,
        render_mode: str | None = None,
        seed: int | None = None,
        **sections: Any,
    ) -> None:
        parts = build_env_parts(num_envs, config, detector, render_mode, **sections)
        self.config = parts.config
        self.detector = parts.detector
        self._core = parts.core
        self.render_mode = render_mode
        super().__init__(int(num_envs), parts.observation_space, parts.action_space)
        self._rngs = [seeding.np_random(None)[0] for _ in range(self.num_envs)]
        self._actions: np.ndarray | None = None
        self._lengths = np.zeros(self.num_envs, dtype=np.int64)
        self._start = time.time()
        if seed is not None:
            self.seed(seed)

    @property
    def core(self) -> InspectionCore:
        return self._core

    # -- VecEnv API -------------------------------------------------------------------
    def seed(self, seed: int | None = None) -> Sequence[None | int]:
        check_seed(seed)
        return super().seed(seed)

    def reset(self):
        for i, s in enumerate(self._seeds):
            if s is not None:
                self._rngs[i] = seeding.np_random(int(s))[0]
        rows = np.arange(self.num_envs)
        self._core.reset_rows(rows, self._rngs)
        self._lengths[:] = 0
        self.reset_infos = [{"leaks_total": int(self._core.leak_count[i])} for i in rows]
        self._reset_seeds()
        self._reset_options()
        return self._core.observe()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=np.float64)

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        actions, self._actions = self._actions, None
        core = self._core
        reward, terminated, truncated, info = core.step(actions)
        self._lengths += 1
        done = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        rows = np.flatnonzero(done)
        if rows.size:
            final_obs = core.observe()
            for i in rows:
                alarm = bool(info["alarm"][i])
                entry = {k: v[i].item() for k, v in info.items() if alarm or k not in ALARM_KEYS}
                entry["terminal_observation"] = final_obs[i]
                entry["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
                entry["episode"] = {
                    "r": float(core.episode_return[i]),
                    "l": int(self._lengths[i]),
                    "t": round(time.time() - self._start, 6),
                }
                infos[i] = entry
            core.reset_rows(rows, [self._rngs[i] for i in rows])
            self._lengths[rows] = 0
        return core.observe(), reward.astype(np.float32), done, infos

    def close(self) -> None:
        return None

    def _indices(self, indices: VecEnvIndices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, (int, np.integer)):
            return [int(indices)]
        return [int(i) for i in indices]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The attribute of every selected sub-env; they share config, spaces and detector."""
        value = getattr(self, attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        raise AttributeError(
            f"cannot set {attr_name!r} per sub-env: the sub-envs share one batched core; build a new "
            "PipeInspectionSB3VecEnv with the changed configuration"
        )

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        """Call a per-sub-env method: ``render`` (an rgb frame of that robot) or any method of
        this adapter, once per selected index."""
        out = []
        for i in self._indices(indices):
            if method_name == "render":
                out.append(render_frame(self._core, i))
            else:
                out.append(getattr(self, method_name)(*method_args, **method_kwargs))
        return out

    def env_is_wrapped(self, wrapper_class, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        if self.render_mode != "rgb_array":
            return [None for _ in range(self.num_envs)]
        return [render_frame(self._core, i) for i in range(self.num_envs)]


__all__ = ["PipeInspectionSB3VecEnv"]
