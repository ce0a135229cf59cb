r"""Speed profiles of dataset traces: the command schedules a speed policy drives, and their kinematics.

A speed policy does not hold a constant speed: exploration noise jitters its command every few
control steps, and its decisions accelerate the robot at the drive's limit, stop it and
reverse it (a re-check). A detector trained only on constant speeds meets all of that for the
first time in the environment. Every trace of a dataset therefore draws one *profile family*
(whatever its kind: leak, clean pipe, joint, deposit), with the weights of
:class:`SpeedProfileParams`:

``constant``
    the command ``v_0`` throughout (the only family before; the default);
``jitter``
    ``v_0 + sigma xi_m`` with ``xi_m ~ N(0, 1)`` redrawn every ``h`` control steps (``sigma`` and
    ``h`` drawn per trace, the hold phase random), over the whole run including the preroll, as
    exploration noise is;
``accelerate``
    a step of the command from ``v_0`` to another speed of the same direction, drawn from
    ``speed_range``: the drive's speed loop (first-order lag ``tau``, ``|dv/dt| <= a_max``)
    runs at its acceleration limit for any step above ``a_max tau``;
``stop``
    the command 0 for ``n_stop`` control steps, then ``v_0`` again;
``reversal``
    a step of the command to the opposite direction at a speed drawn from ``speed_range``.

The steps happen at a control step drawn uniformly from ``[k_0 - 10, K - 1]`` (``k_0`` the
step in which the trace starts, ``K`` the last), so the transient, not only its end, falls in
the trace. Commands are held to ``|v| <= robot.max_speed``.

Where the features go
---------------------
A feature meant to pass the membrane centre at trace sample ``e`` is placed where the robot is
then. For the ``constant`` family that is the closed form of :mod:`.generate`; for the others
:func:`kinematics` integrates the drive's speed loop exactly as the simulator's kernel does
(per substep of length ``h``: ``a = clip((v_c - v) / tau, -a_max, a_max)``, ``s += h v``,
``v += h a``), and the stored label is read back from the simulator's own kinematics.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config.checks import NONNEGATIVE, ConfigError, checked, int_pair, interval, validate

PROFILE_NAMES = ("constant", "jitter", "accelerate", "stop", "reversal")
PROFILE_CONSTANT, PROFILE_JITTER, PROFILE_ACCELERATE, PROFILE_STOP, PROFILE_REVERSAL = range(len(PROFILE_NAMES))
# Control steps before the trace starts from which a step change may be drawn.
LEAD_STEPS = 10


@dataclass(frozen=True)
class SpeedProfileParams:
    """Weights and settings of the speed-profile families (see the module docstring).

    Parameters
    ----------
    constant, jitter, accelerate, stop, reversal : float
        Relative weights of the families; the default is constant speeds only.
    jitter_std : (float, float)
        Range of the jitter's standard deviation ``sigma``, m/s, uniform per trace.
    jitter_hold_steps : (int, int)
        Inclusive range of the control steps ``h`` each jitter value is held.
    stop_steps : (int, int)
        Inclusive range of the control steps ``n_stop`` of a stop.
    """

    constant: float = checked(1.0, NONNEGATIVE)
    jitter: float = checked(0.0, NONNEGATIVE)
    accelerate: float = checked(0.0, NONNEGATIVE)
    stop: float = checked(0.0, NONNEGATIVE)
    reversal: float = checked(0.0, NONNEGATIVE)
    jitter_std: tuple[float, float] = checked((0.03, 0.2), interval())
    jitter_hold_steps: tuple[int, int] = checked((1, 10), int_pair(minimum=1))
    stop_steps: tuple[int, int] = checked((2, 20), int_pair(minimum=1))

    def __post_init__(self) -> None:
        validate(self)
        name = type(self).__name__
        weights = [getattr(self, k) for k in PROFILE_NAMES]
        if sum(weights) <= 0.0:
            raise ConfigError(f"{name}: the family weights {dict(zip(PROFILE_NAMES, weights))} are all zero")
        if self.jitter_std[0] < 0.0:
            raise ConfigError(f"{name}.jitter_std must be >= 0, got {list(self.jitter_std)}")

    @property
    def probabilities(self) -> np.ndarray:
        """Probabilities of ``PROFILE_NAMES``."""
        weights = np.array([getattr(self, k) for k in PROFILE_NAMES], dtype=np.float64)
        return weights / weights.sum()

    @property
    def only_constant(self) -> bool:
        return all(getattr(self, k) == 0.0 for k in PROFILE_NAMES[1:])


def draw_profiles(profiles: SpeedProfileParams, speed_range, n: int, steps: int, rng: np.random.Generator) -> dict:
    """Random settings of ``n`` traces' profiles over ``steps`` control steps (every quantity
    for every row, so the draws consumed do not depend on the families drawn)."""
    return dict(
        profile=rng.choice(len(PROFILE_NAMES), size=n, p=profiles.probabilities).astype(np.uint8),
        profile_step_fraction=rng.uniform(size=n),
        profile_speed=rng.uniform(speed_range[0], speed_range[1], n),
        jitter_std=rng.uniform(profiles.jitter_std[0], profiles.jitter_std[1], n),
        jitter_hold=rng.integers(profiles.jitter_hold_steps[0], profiles.jitter_hold_steps[1] + 1, n),
        jitter_phase=rng.uniform(size=n),
        stop_steps=rng.integers(profiles.stop_steps[0], profiles.stop_steps[1] + 1, n),
        jitter_normals=rng.standard_normal((n, steps)),  # value m of a row's jitter is its m-th
    )


def command_schedule(draw: dict, speed: np.ndarray, steps: int, first_step: int, max_speed: float) -> np.ndarray:
    """Signed speed commands (m/s), ``(n, steps)``, of every trace's profile.

    Parameters
    ----------
    draw : dict
        From :func:`draw_profiles`.
    speed : (n,) float
        The initial signed speed ``v_0`` of each trace.
    steps : int
        Control steps simulated (preroll and trace).
    first_step : int
        The control step in which the trace starts.
    max_speed : float
        ``robot.max_speed``: commands are held to ``[-max_speed, max_speed]``.
    """
    k = np.arange(steps)[None, :]
    profile = draw["profile"][:, None]
    normals = draw["jitter_normals"]
    commands = np.repeat(speed[:, None], steps, axis=1)
    # Jitter: value m = floor((k + phase h) / h) held for h steps.
    hold = draw["jitter_hold"][:, None]
    index = (k + np.floor(draw["jitter_phase"][:, None] * hold).astype(np.int64)) // hold
    jitter = draw["jitter_std"][:, None] * np.take_along_axis(normals, np.minimum(index, steps - 1), axis=1)
    commands = np.where(profile == PROFILE_JITTER, commands + jitter, commands)
    lo = max(first_step - LEAD_STEPS, 0)
    at = lo + np.minimum((draw["profile_step_fraction"] * (steps - lo)).astype(np.int64), steps - 1 - lo)
    after = k >= at[:, None]
    sign = np.sign(speed)[:, None]
    new = draw["profile_speed"][:, None]
    commands = np.where((profile == PROFILE_ACCELERATE) & after, sign * new, commands)
    commands = np.where((profile == PROFILE_REVERSAL) & after, -sign * new, commands)
    stopped = after & (k < at[:, None] + draw["stop_steps"][:, None])
    commands = np.where((profile == PROFILE_STOP) & stopped, 0.0, commands)
    return np.clip(commands, -max_speed, max_speed)


def kinematics(
    position: float,
    speed: np.ndarray,
    commands: np.ndarray,
    samples_per_step: int,
    substeps_per_sample: int,
    substep_s: float,
    tau: float,
    max_acceleration: float,
):
    """Position and speed after every sample, ``(n, steps * S)`` each, under ``commands``.

    The drive's speed loop of the simulator kernel (module docstring), in NumPy over the batch.
    """
    n, steps = commands.shape
    s = np.full(n, float(position))
    v = np.asarray(speed, dtype=np.float64).copy()
    total = steps * samples_per_step
    pos, vel = np.empty((n, total)), np.empty((n, total))
    h = substep_s
    for j in range(total):
        target = commands[:, j // samples_per_step]
        for _ in range(substeps_per_sample):
            accel = np.clip((target - v) / tau, -max_acceleration, max_acceleration)
            s = s + h * v
            v = v + h * accel
            wall = s < 0.0
            s = np.where(wall, 0.0, s)
            v = np.where(wall, np.maximum(v, 0.0), v)
        pos[:, j], vel[:, j] = s, v
    return pos, vel
