"""Native Gymnasium ``VectorEnv`` of the pipe-inspection environments: N robots in one batched core.

It follows ``gymnasium.envs.classic_control.cartpole.CartPoleVectorEnv``: one state array,
one call per step, ``metadata["autoreset_mode"]`` set, and the three autoreset modes. The
episode logic is :class:`~leakgym.envs.core.InspectionCore`'s, shared with the single env;
sub-environment ``i`` seeded with ``seed + i`` plays the same episodes as
``PipeInspectionEnv`` reset with that seed.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .build import RENDER_MODES, build_env_parts
from .core import ALARM_KEYS, InspectionCore
from .pipe_inspection import PipeInspectionEnv, check_seed
from .render import render_frame


def _with_masks(values: dict[str, np.ndarray], mask: np.ndarray) -> dict[str, np.ndarray]:
    """Gymnasium's vector info layout: each key beside a ``_key`` boolean mask (each mask its
    own row of one fresh block: one allocation, not one copy per key)."""
    masks = np.empty((len(values), mask.shape[0]), dtype=bool)
    masks[...] = mask
    out: dict[str, np.ndarray] = {}
    for (key, value), row in zip(values.items(), masks):
        out[key] = value
        out[f"_{key}"] = row
    return out


class PipeInspectionVectorEnv(VectorEnv):
    """``num_envs`` independent pipe inspections advanced together (see ``PipeInspectionEnv``
    for the action, observation, reward and episode-end tables, which hold per sub-env).

    Parameters
    ----------
    num_envs : int
        Number of sub-environments.
    autoreset_mode : AutoresetMode or str
        ``NEXT_STEP`` (default): a finished sub-env resets on the following ``step``, whose
        action it ignores. ``SAME_STEP``: it resets within the finishing step, and ``infos``
        carries ``final_obs`` and ``final_info``. ``DISABLED``: reset finished sub-envs with
        ``reset(options={"reset_mask": mask})`` before stepping them again.
    config, detector, render_mode, **sections
        As for :class:`PipeInspectionEnv`.

    Notes
    -----
    Infos are a dict of arrays of length ``num_envs``, each with a ``_key`` mask.
    """

    metadata = {"render_modes": list(RENDER_MODES), "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        config: Any = None,
        detector: Any = None,
        render_mode: str | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        **sections: Any,
    ) -> None:
        parts = build_env_parts(num_envs, config, detector, render_mode, **sections)
        self.autoreset_mode = AutoresetMode(autoreset_mode)
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode}
        self.num_envs = int(num_envs)
        self.config = parts.config
        self.detector = parts.detector
        self._core = parts.core
        self.render_mode = render_mode
        self.single_observation_space = parts.observation_space
        self.single_action_space = parts.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._rngs: list[np.random.Generator] = [seeding.np_random(None)[0] for _ in range(self.num_envs)]
        self._needs_reset = np.zeros(self.num_envs, dtype=bool)

    @property
    def core(self) -> InspectionCore:
        return self._core

    def _seeds(self, seed) -> list[int | None]:
        if seed is None or isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            check_seed(seed)
            return [None if seed is None else int(seed) + i for i in range(self.num_envs)]
        if isinstance(seed, (list, tuple)) and len(seed) == self.num_envs:
            for s in seed:
                check_seed(s)
            return list(seed)
        raise TypeError(f"seed must be None, an int or a list of {self.num_envs} ints, got {seed!r}")

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        """Reset all sub-envs, or those in ``options["reset_mask"]``; ``seed`` as SyncVectorEnv
        (an int seeds sub-env ``i`` with ``seed + i``)."""
        seeds = self._seeds(seed)
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if mask is None:
            mask = np.ones(self.num_envs, dtype=bool)
        elif not (isinstance(mask, np.ndarray) and mask.dtype == np.bool_ and mask.shape == (self.num_envs,)):
            raise ValueError(f"options['reset_mask'] must be a bool array of shape ({self.num_envs},), got {mask!r}")
        rows = np.flatnonzero(mask)
        for i in rows:
            if seeds[i] is not None:
                self._rngs[i] = seeding.np_random(seeds[i])[0]
        self._core.reset_rows(rows, [self._rngs[i] for i in rows])
        self._needs_reset[rows] = False
        return self._core.observe(), _with_masks(self._reset_info(), mask)

    def _reset_info(self) -> dict[str, np.ndarray]:
        core = self._core
        return {
            "leaks_total": core.leak_count.copy(),
            "pressure": core.sim.pressure.copy(),
            "section_length": core.sim.section_length.copy(),
        }

    def _merge_reset_info(self, infos: dict[str, np.ndarray], rows: np.ndarray) -> None:
        """Put the reset info of the sub-envs in ``rows`` into ``infos``, as SyncVectorEnv does."""
        for key, value in self._reset_info().items():
            infos[key] = np.where(rows, value, infos[key]) if key in infos else value
            infos[f"_{key}"] = infos.get(f"_{key}", np.zeros(self.num_envs, dtype=bool)) | rows

    def step(self, actions):
        core = self._core
        commands = core.check_action(actions)  # refuse NaN/inf before anything changes (the autoreset below)
        resetting = (
            self._needs_reset.copy()
            if self.autoreset_mode == AutoresetMode.NEXT_STEP
            else np.zeros(self.num_envs, dtype=bool)
        )
        if self.autoreset_mode == AutoresetMode.DISABLED and self._needs_reset.any():
            raise RuntimeError(
                f"sub-environments {np.flatnonzero(self._needs_reset).tolist()} have finished; with "
                "autoreset_mode=DISABLED reset them with reset(options={'reset_mask': mask}) first"
            )
        any_reset = bool(resetting.any())
        if any_reset:
            rows = np.flatnonzero(resetting)
            core.reset_rows(rows, [self._rngs[i] for i in rows])
        active = ~resetting
        reward, terminated, truncated, step_info = core.step_checked(commands, active)
        done = terminated | truncated
        infos = _with_masks(step_info, active)
        alarm_masks = np.empty((len(ALARM_KEYS), self.num_envs), dtype=bool)
        np.logical_and(active, step_info["alarm"], out=alarm_masks)
        for key, row in zip(ALARM_KEYS, alarm_masks):
            infos[f"_{key}"] = row
        if any_reset:
            self._merge_reset_info(infos, resetting)
        if self.autoreset_mode == AutoresetMode.SAME_STEP and done.any():
            final_obs = core.observe()
            rows = np.flatnonzero(done)
            final = np.full(self.num_envs, None, dtype=object)
            for i in rows:
                final[i] = final_obs[i]
            infos["final_obs"], infos["_final_obs"] = final, done.copy()
            infos["final_info"] = _with_masks({k: v.copy() for k, v in step_info.items()}, done)
            infos["_final_info"] = done.copy()
            # As in SyncVectorEnv, a reset sub-env's top-level info is its reset info only.
            for key in step_info:
                infos[f"_{key}"] = infos[f"_{key}"] & ~done
            core.reset_rows(rows, [self._rngs[i] for i in rows])
            self._merge_reset_info(infos, done)
        self._needs_reset = (
            done if self.autoreset_mode != AutoresetMode.SAME_STEP else np.zeros(self.num_envs, dtype=bool)
        )
        # The core's reward and flags are fresh arrays of this step: no copies needed.
        return core.observe(), reward, terminated, truncated, infos

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return tuple(render_frame(self._core, i) for i in range(self.num_envs))


__all__ = ["PipeInspectionVectorEnv", "PipeInspectionEnv"]
