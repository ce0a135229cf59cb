"""The single Gymnasium environment of every registered id, a thin shell over the core."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.error import ResetNeeded

from .build import RENDER_MODES, build_env_parts
from .config import InspectionConfig
from .core import InspectionCore
from .episode import blank_output
from .render import render_frame


def check_seed(seed) -> None:
    """Refuse seeds that are not ``None`` or a non-negative int, naming the value."""
    if seed is None:
        return
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise TypeError(f"seed must be None or a non-negative int, got {seed!r} ({type(seed).__name__})")


class PipeInspectionEnv(gym.Env):
    """Inspect a pipe section for leaks by choosing the robot's speed.

    A robot carrying the gimballed drum of Chatzigeorgiou et al. travels along a pipe
    section with 0-3 leaks, pipe joints and leak-like deposits. A detector (by default the
    model-based matched filter) scores the two force channels every control step and
    raises alarms. The agent trades inspection speed against signal quality: slower travel
    gives a better seal, less roughness and vibration noise, and so more and better
    detections; it may also reverse to pass a suspicious spot again.

    ## Action Space

    ``Box(-1, 1, (1,), float32)``: the speed command, mapped to ``[-v_max, v_max]`` with
    ``robot.max_speed`` = 1.3 m/s. The speed follows the command through a first-order lag
    (``robot.speed_time_constant_s`` = 0.15 s) with ``|dv/dt| <= robot.max_acceleration`` =
    2 m/s^2. Values outside [-1, 1] are clipped; NaN/inf or a wrong shape raises ValueError; ``step()`` after
    the episode ended (terminated or truncated) without ``reset()`` raises
    ``gymnasium.error.ResetNeeded``.

    ## Observation Space

    ``Box(float32)`` of size ``2 * W + 13`` (W = ``observation.window_samples`` = 100):

    | index | observation | unit / scaling |
    |---|---|---|
    | 0 .. W-1 | sensor A force y1, the last W samples (1 kHz), oldest first | N / 0.5, clipped to +-20 |
    | W .. 2W-1 | sensor B force y2, same samples | N / 0.5, clipped to +-20 |
    | 2W | speed | v / v_max, [-1, 1] |
    | 2W+1 | last speed command | [-1, 1] |
    | 2W+2 | detector score | score / threshold, [0, 4] |
    | 2W+3, 2W+4 | detector angle estimate | cos, sin of phi_hat times min(1, score / threshold) |
    | 2W+5 | strongest recent response | score / threshold over the last 1.5 s, [0, 4] |
    | 2W+6 | offset from that response | m, clipped to [-1, 1] |
    | 2W+7 | distance to the next joint ahead | / joint spacing (6 m), [0, 1] |
    | 2W+8 | distance past the last joint | / joint spacing, [0, 1] |
    | 2W+9 | progress | position / section length, [0, 1] |
    | 2W+10 | mission time | t / time limit, [0, 1] |
    | 2W+11 | alarms raised | count / 5, [0, 1] |
    | 2W+12 | line pressure | / 6 bar, [0, 2] |

    ## Rewards

    | term (``info`` key) | when | default |
    |---|---|---|
    | ``reward_time`` | every step | -0.25 per s of mission time (-0.005 per 20 ms step) |
    | ``reward_found`` | an alarm finds a new leak (within 0.15 m) | +10, plus +5 exp(-(phi error / 20 deg)^2) |
    | ``reward_false_alarm`` | an alarm matches no leak | -4 |
    | ``reward_missed`` | at episode end, per leak never found | -10 |

    A repeated alarm at a leak already found is a re-check: neither rewarded nor penalised.

    ## The inspection task and the paper's task

    The sections above describe the paper's task (``leakgym/PaperInspection-v0``: every
    setting at its field default). The inspection task (``leakgym/PipeInspection-v4``) changes
    the physics and the scenarios (``configs/env/v1.yaml``, ``docs/physics.md``) and the task's
    timing, observation and reward timing (each a config field whose default is the paper's):

    | setting | paper | inspection | effect |
    |---|---|---|---|
    | ``episode.decision_period_s`` | None (20 ms) | 0.06 s | one ``step`` = 3 control steps with the same command; the detector still scores every 20 ms, alarms and rewards accumulate over the repeat, and an episode can end mid-repeat |
    | ``observation.mode`` | ``both`` | ``features`` | ``both``: force windows then scalars; ``features``: scalars only; ``traces``: windows only |
    | ``observation.history_bins`` | 0 | 3 | score history over position: ``score_history_-3 .. +3``, the strongest score / threshold ([0, 4]) located in each 0.1 m bin around the robot, behind first |
    | ``observation.pass_features`` | false | true | ``passes_behind``, ``passes_ahead``: entries into the bin 0.3 m behind / ahead, / 4, [0, 1] (3 entries: the spot was re-checked) |
    | ``reward.miss_timing`` | ``episode_end`` | ``passed`` | the -10 of a missed leak is charged when the robot is 0.15 + 0.5 m past it, refunded if a later pass finds it; the episode total is the paper task's |

    The inspection task's observation is ``Box(float32)`` of size 22: the 13 scalars above (same order and
    bounds, indices 0-12), then the 7 score-history bins (13-19), then the 2 pass counts
    (20, 21). The decision period of 0.06 s was chosen by
    ``benchmarks/sweep_decision_period.py`` on tuning sections (seeds 6000-6099, the matched
    filter in the loop): it keeps the heuristic at its best (slower decisions make its
    re-checks and joint zones coarse) at the highest PPO training rate, while one-seed PPO
    returns do not separate it from the paper's 20 ms.

    ## Implementation options

    Three settings change only how results are rounded, never the task; each default is the
    fastest correct choice, and ``gym.make`` takes each as a keyword section:

    | option | inspection task default | other value | effect |
    |---|---|---|---|
    | ``episode.batch_invariant`` | true | false | a single env and sub-env ``i`` of any vector env play the same episodes bit for bit with the detector the env builds (matched filter, LeakNet, input reconstructor): a window scored alone gets the bits of a larger batch, and a robot whose episode ends within a decision keeps its last score in its final observation (false resets it to 0 while other robots of the batch run on) |
    | ``noise.normal_generator`` | ziggurat | box_muller | the kernel's noise normals by the ziggurat method (``leakgym.physics.ziggurat``): the same distribution at about half the cost of Box-Muller, other bits |
    | ``timing.kernel_layout`` | robots_innermost | per_robot | the compiled kernel runs each RK4 substep for a block of robots in one vectorised loop (``leakgym.physics.lanes``): the same equations, rounded differently (reciprocal inertias, sines and cosines by angle addition, anchored to libm every 20 samples); the drum and the readings agree with ``per_robot`` to within the sensor's resolution |

    ## Environment ids

    Every registered id (``leakgym.envs.ENV_TABLE`` holds this table as data). An id kept for
    reproducibility is a deprecated alias, removed in 0.3.0: ``gym.make`` of it warns once per
    process, and the recommended id of its task with the options listed plays the same
    episodes bit for bit.

    | id | task | status | implementation options |
    |---|---|---|---|
    | `leakgym/PipeInspection-v4` | inspection | recommended | `episode.batch_invariant=True`, `noise.normal_generator='ziggurat'`, `timing.kernel_layout='robots_innermost'` |
    | `leakgym/PaperInspection-v0` | paper | recommended | `episode.batch_invariant=False`, `noise.normal_generator='box_muller'`, `timing.kernel_layout='per_robot'` |
    | `leakgym/PipeInspection-v3` | inspection | kept for reproducibility (use `leakgym/PipeInspection-v4`) | `episode.batch_invariant=True`, `noise.normal_generator='ziggurat'`, `timing.kernel_layout='per_robot'` |
    | `leakgym/PipeInspection-v2` | inspection | kept for reproducibility (use `leakgym/PipeInspection-v4`) | `episode.batch_invariant=True`, `noise.normal_generator='box_muller'`, `timing.kernel_layout='per_robot'` |
    | `leakgym/PipeInspection-v1` | inspection | kept for reproducibility (use `leakgym/PipeInspection-v4`) | `episode.batch_invariant=False`, `noise.normal_generator='box_muller'`, `timing.kernel_layout='per_robot'` |
    | `leakgym/PipeInspection-v0` | paper | kept for reproducibility (use `leakgym/PaperInspection-v0`) | `episode.batch_invariant=False`, `noise.normal_generator='box_muller'`, `timing.kernel_layout='per_robot'` |

    ## Version History

    * ``PipeInspection-v4``: the kernel's robots-innermost layout (``timing.kernel_layout``).
      Recommended; from 0.2.0 ids count versions of the task only, and options that change
      rounding alone are implementation options.
    * ``PipeInspection-v3``: ziggurat normals (``noise.normal_generator``); kept for reproducibility.
    * ``PipeInspection-v2``: batch invariance (``episode.batch_invariant``); kept for reproducibility.
    * ``PipeInspection-v1``: the inspection task: the physical envelope of ``docs/physics.md``,
      leaks of 0.5-3 mm at 2-6 bar, 0.06 s decisions, the feature observation, misses charged
      when passed; kept for reproducibility.
    * ``PaperInspection-v0`` (``PipeInspection-v0`` before 0.2.0, kept as a deprecated alias):
      the paper's task, unchanged since the first release.

    ## Starting State

    The robot rests at the start of the section (position 0, speed 0), drum at rest. Every
    reset draws a new section: leaks (angle uniform, diameter log-uniform 1-8 mm, clustered
    near joints), line pressure (1-6 bar), joints every 6 m, 0-3 deposits, and a drum whose
    parameters vary by 3 %.

    ## Episode End

    * ``terminated``: the robot reaches the end of the section (24 m).
    * ``truncated``: mission time reaches ``episode.max_time_s`` = 120 s.

    ## Arguments

    ``gym.make("leakgym/PipeInspection-v4", config=None, detector=None, render_mode=None,
    **sections)``. ``config`` is a YAML path or mapping with any of the sections ``drum``,
    ``contact``, ``noise``, ``sensor``, ``robot``, ``timing``, ``scenario``, ``reward``,
    ``observation``, ``episode``; keyword ``sections`` override it key by key, for example
    ``noise={"roughness": False}``. Every default is the field default of the matching
    dataclass (``leakgym.envs.config``, ``leakgym.physics.model_params``,
    ``leakgym.scenario.ScenarioParams``). ``detector``: ``None``/``"matched_filter"``, a
    ``.pt`` checkpoint of a trained classifier, a mapping, or any object meeting
    :class:`leakgym.detectors.LeakDetector`.

    ## Learning from scratch

    The action is the speed command itself, so a policy whose output starts at 0 (the mean
    of a fresh Gaussian policy) commands 0 m/s: the robot stays at the start until the time
    limit and only the time cost and the misses reach it. Wrap the env (single or vector)
    with :func:`leakgym.wrappers.cruise_action` to make action 0 a cruising speed (default
    0.5, i.e. 0.65 m/s; the agent acts in ``[-1.5, 0.5]`` and the env gets ``a + 0.5``). It
    is Gymnasium's ``RescaleAction``: the task is unchanged. Returns are of order 10 per
    episode (+10 to +15 per leak found, -10 per leak missed, -4 per false alarm, -0.25 per
    second), so reward normalisation (``gymnasium.wrappers.vector.NormalizeReward``) suits
    the usual PPO settings. ``contrib/cleanrl_ppo.py`` trains such an agent and enters it
    in the benchmark (:mod:`leakgym.benchmark`).

    ## Info

    Reward terms (above), ``position`` (m), ``speed`` (m/s), ``time`` (s), ``detector_score``,
    ``detector_phi`` (rad), ``alarm`` (bool) with ``alarm_position``, ``alarm_phi``,
    ``alarm_size``, ``alarm_matched``, ``alarm_phi_error`` (NaN without an alarm),
    ``leaks_found``, ``leaks_total``, ``false_alarms``, ``alarms``, ``rechecks``,
    ``reversals``, ``missed``, ``episode_return``.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 50}

    def __init__(
        self, config: Any = None, detector: Any = None, render_mode: str | None = None, **sections: Any
    ) -> None:
        parts = build_env_parts(1, config, detector, render_mode, **sections)
        self.config: InspectionConfig = parts.config
        self.detector = parts.detector
        self._core = parts.core
        self.render_mode = render_mode
        self.action_space = parts.action_space
        self.observation_space = parts.observation_space
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self.config.timing.control_period_s))}
        self._episode_over = False
        # The decision's output blocks, written afresh by every step (it returns copies: Python scalars).
        self._out = blank_output(1)

    @property
    def core(self) -> InspectionCore:
        return self._core

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        check_seed(seed)
        super().reset(seed=seed)
        self._core.reset_rows([0], [self.np_random])
        self._episode_over = False
        return self._core.observe()[0], self._reset_info()

    def _reset_info(self) -> dict[str, Any]:
        core = self._core
        return {
            "leaks_total": int(core.leak_count[0]),
            "pressure": float(core.sim.pressure[0]),
            "section_length": float(core.sim.section_length[0]),
        }

    def step(self, action):
        if self._episode_over:  # gymnasium semantics: an ended episode needs reset() first
            raise ResetNeeded("step() called after the episode ended (terminated or truncated); call reset() first")
        core = self._core
        out = core.decide(core.check_action(np.asarray(action, dtype=np.float64).reshape(1, -1)), None, self._out)
        terminated, truncated = bool(out.terminated[0]), bool(out.truncated[0])
        self._episode_over = terminated or truncated
        return core.observe()[0], float(out.reward[0]), terminated, truncated, core.row_info(out, 0)

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return render_frame(self._core, 0)
