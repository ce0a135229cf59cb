"""Dataset generation: draw traces from the batched simulator and write them chunk by chunk.

Each trace is one robot of a :class:`~leakgym.simulator.BatchSimulator` batch, driven with
one of the speed profiles of :mod:`.profiles` (a constant speed, command jitter, an
acceleration, a stop, a reversal) past at most one feature placed for it (a leak, a joint
bead or a deposit), or past clean pipe, or through a change of speed command. The simulator
does all the physics; this module only places features, picks commands and cuts the outputs.

Geometry of a trace
-------------------
The robot starts at ``x_0`` with speed ``v`` and is simulated for ``P`` preroll samples
(dropped) and then the ``L = W + (C - 1) S`` samples of the trace. The simulator reports the
position after each sample, ``s_j = x_0 + v (j + 1) T_s``, so a feature placed at

.. math:: x_f = x_0 + v\\,(P + e + 1 + \\delta)\\, T_s, \\qquad
          e = W - 1 - u, \\quad u \\in \\{0, .., S - 1\\}, \\quad \\delta \\in [-1/2, 1/2)

passes the membrane centre at trace sample ``e``: it enters the newest end of call 0's
window at a uniformly random phase of the control step and then moves through every later
call, ``S`` samples earlier each time, as it does in the environment. For the other
speed profiles the feature goes where the drive's speed loop puts the robot at that sample
(:func:`.profiles.kinematics`). The stored label ``event_sample`` is not this formula but is
read back from the simulator's own kinematics output (the sample whose position is nearest
``x_f``).
"""

from __future__ import annotations

import dataclasses

import math
import os
import time
import zlib
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

import numpy as np

from ..envs.registry import env_id_for_version
from ..version import __version__
from ..physics.contact import FEATURE_DEPOSIT, FEATURE_JOINT, FEATURE_LEAK
from ..physics.drum_params import LUMPED_FIELDS, LumpedDrum
from ..provenance import provenance
from ..scenario import BAR, Scenario, draw_section_physics, feature_row
from ..simulator import BatchSimulator, SimulatorParams
from ..config.checks import ConfigError, require_int
from ..config.build import to_dict
from .config import (
    KIND_DEPOSIT,
    KIND_JOINT,
    KIND_LEAK,
    KIND_NAMES,
    KIND_SPEED_CHANGE,
    DatasetConfig,
    SamplingParams,
    dataset_config,
)
from .profiles import PROFILE_CONSTANT, command_schedule, draw_profiles, kinematics
from .storage import FORMAT, NpyAppender, staging_directory, write_manifest

START_POSITION = 2.0  # m; far enough from the section start for a reversing robot
SECTION_LENGTH = 4.0  # m

# name -> (dtype, per-trace shape with "L" for the trace length, unit, description)
FIELDS: dict[str, tuple[str, tuple, str, str]] = {
    "forces": (
        "float32",
        ("L", 2),
        "N",
        "sensor readings y1, y2 (Eq. 13 with pipe noise and the FSR model), oldest sample first",
    ),
    "speed": ("float32", ("L",), "m/s", "robot speed at each sample (negative when reversing)"),
    "pressure": ("float32", (), "Pa", "line pressure (known to the robot)"),
    "direction": ("int8", (), "1", "+1 travelling forward, -1 reversing (sign of the speed at the start)"),
    "kind": ("uint8", (), "1", "0 leak, 1 clean pipe, 2 joint, 3 deposit, 4 speed change"),
    "profile": (
        "uint8",
        (),
        "1",
        "speed profile: 0 constant, 1 jitter, 2 accelerate, 3 stop, 4 reversal (leakgym.datasets.profiles)",
    ),
    "leak": ("bool", (), "1", "a leak passes under the membrane in the trace"),
    "event_sample": (
        "int16",
        (),
        "sample",
        "trace sample at which the leak/joint/deposit centre is under the "
        "membrane centre, from the simulator's kinematics (-1: no feature); "
        "the lag in call k is event_sample - k * stride",
    ),
    "phi": ("float32", (), "rad", "leak angle around the circumference, [0, 2 pi) (NaN without a leak)"),
    "diameter": ("float32", (), "m", "leak hole diameter (NaN without a leak)"),
    "fz_peak": (
        "float32",
        (),
        "N",
        "peak |F_z| of the leak's tangential force over the trace, from the "
        "simulator's truth output (0 without a leak)",
    ),
    "other_fz_peak": ("float32", (), "N", "peak |F_z| of joints and deposits over the trace (truth output)"),
    "confounder_size": (
        "float32",
        (),
        "m",
        "axial length of the joint bead or deposit, or of the joint a leak sits at (NaN otherwise)",
    ),
    "confounder_load": (
        "float32",
        (),
        "N",
        "peak normal force of the joint bead or deposit, or of the joint a leak sits at (NaN otherwise)",
    ),
}


def _batch_rng(seed: int, split: str, batch: int) -> np.random.Generator:
    """Independent stream per (seed, split, batch): a split's bytes do not depend on the others."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(zlib.crc32(split.encode()), batch)))


def batch_factors(bounds, seed: int, split: str, batches: int, stream: int = 1) -> np.ndarray | None:
    """Each batch's factor, log-uniform in ``bounds`` (None: no randomisation), drawn on a
    stream of its own (``stream`` 1: the noise scale, 2: the drum spread) so the batches' trace
    draws stay those of ``_batch_rng``."""
    if bounds is None:
        return None
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(zlib.crc32(split.encode()), batches, stream)))
    return np.exp(rng.uniform(np.log(bounds[0]), np.log(bounds[1]), batches))


def batch_params(params: SimulatorParams, noise_scale: float | None, drum_variation: float | None) -> SimulatorParams:
    """``params`` of one batch: its noise factor and drum spread, where randomised."""
    if noise_scale is not None:
        params = dataclasses.replace(params, noise=params.noise.scaled(noise_scale))
    if drum_variation is not None:
        params = dataclasses.replace(
            params, scenario=dataclasses.replace(params.scenario, drum_variation=float(drum_variation))
        )
    return params


def _uniform(rng: np.random.Generator, bounds, n: int) -> np.ndarray:
    return rng.uniform(bounds[0], bounds[1], n)


def draw_batch(
    params: SimulatorParams, sampling: SamplingParams, n: int, rng: np.random.Generator, steps: int = 1
) -> dict:
    """Draw the random settings of ``n`` traces over ``steps`` control steps (every quantity
    for every row, so the draws consumed do not depend on the kinds drawn). The speed
    profiles are drawn last, so the other draws are those of datasets made before them."""
    sc = params.scenario
    kind = rng.choice(len(KIND_NAMES), size=n, p=np.asarray(sampling.kind_probabilities))
    direction = np.where(rng.uniform(size=n) < sampling.reverse_fraction, -1, 1).astype(np.int8)
    speed = direction * _uniform(rng, sampling.speed_range, n)
    log_d = np.log(np.asarray(sc.leak_diameter_mm_range) * 1e-3)
    out = dict(
        kind=kind.astype(np.uint8),
        direction=direction,
        speed=speed,
        phi=rng.uniform(0.0, 2.0 * math.pi, n),
        diameter=np.exp(_uniform(rng, log_d, n)),
        pressure=_uniform(rng, sc.pressure_bar_range, n) * BAR,
        phase_u=rng.integers(0, params.timing.samples_per_control_step, n),
        delta=rng.uniform(-0.5, 0.5, n),
        joint_size=_uniform(rng, sc.joint_length_range, n),
        joint_load=_uniform(rng, sc.joint_force_range, n),
        deposit_size=_uniform(rng, sc.deposit_length_range, n),
        deposit_load=_uniform(rng, sc.deposit_force_range, n),
        change_fraction=rng.uniform(size=n),
        change_speed=_uniform(rng, sampling.speed_range, n),
        change_reverse=rng.uniform(size=n) < sampling.speed_change_reverse_fraction,
        drum=LumpedDrum.randomized(params.drum, n, rng, sc.drum_variation).packed(),
        noise_key=rng.integers(0, 2**63, n, dtype=np.int64),
        vibration_phase=rng.uniform(0.0, 2.0 * math.pi, n),
        # Per-section physics (v1: mu, seal time, FSR gains); draws nothing when v0.
        section=draw_section_physics(sc, rng, n, params.contact.friction_coefficient),
    )
    out.update(draw_profiles(sampling.profiles, sampling.speed_range, n, steps, rng))
    if sampling.leaks_at_joints:  # drawn after everything else: the other draws stay as they were
        out.update(
            at_joint=rng.uniform(size=n) < sc.leak_at_joint_fraction,
            joint_offset=rng.uniform(-0.5, 0.5, n),
            joint_phi=rng.uniform(0.0, 2.0 * math.pi, n),
        )
    return out


def _scenario(draw: dict, i: int, feature: np.ndarray | None) -> Scenario:
    drum = LumpedDrum(**{name: draw["drum"][i : i + 1, j] for j, name in enumerate(LUMPED_FIELDS)})
    features = np.zeros((1, 8)) if feature is None else np.atleast_2d(feature)
    return Scenario(
        features=features,
        joint_positions=np.zeros(0),
        pressure=float(draw["pressure"][i]),
        drum=drum,
        noise_key=int(draw["noise_key"][i]),
        vibration_phase=float(draw["vibration_phase"][i]),
        section_length=SECTION_LENGTH,
        section=draw["section"][i],
    )


# How many batches a parallel ``map_batches`` holds at once (bounds the memory in flight).
BATCHES_IN_FLIGHT = 8


def simulate_task(
    params: SimulatorParams,
    sampling: SamplingParams,
    config: DatasetConfig,
    n: int,
    seed: int,
    split: str,
    batch: int,
    leaks: str = "drawn",
    leak_shift: LeakShift | None = None,
    exact_forces: bool = False,
) -> dict[str, np.ndarray]:
    """Batch ``batch`` of ``split`` (:func:`simulate_batch` on its own random stream): the unit
    of work that ``map_batches`` may run in another process."""
    return simulate_batch(
        params,
        sampling,
        config,
        n,
        _batch_rng(seed, split, batch),
        leaks=leaks,
        leak_shift=leak_shift,
        exact_forces=exact_forces,
    )


def split_factors(
    config: DatasetConfig, seed: int, split: str
) -> tuple[list[int], np.ndarray | None, np.ndarray | None]:
    """``(sizes, noise factors, drum spreads)`` of the batches of ``split`` (None: not randomised)."""
    spec = config.splits[split]
    sizes = [min(config.batch_size, spec.traces - start) for start in range(0, spec.traces, config.batch_size)]
    scales = batch_factors(spec.noise_scale_range, seed, split, len(sizes), stream=1)
    spreads = batch_factors(spec.drum_variation_range, seed, split, len(sizes), stream=2)
    return sizes, scales, spreads


def split_tasks(config: DatasetConfig, seed: int, split: str) -> list[tuple]:
    """The :func:`simulate_task` arguments of every batch of ``split``, in batch order: each
    batch's parameters (its noise factor and drum spread where randomised), sampling, size."""
    params, sampling = config.split_params(split)
    sizes, scales, spreads = split_factors(config, seed, split)
    return [
        (
            batch_params(params, None if scales is None else scales[b], None if spreads is None else spreads[b]),
            sampling,
            config,
            n,
            seed,
            split,
            b,
        )
        for b, n in enumerate(sizes)
    ]


LEAK_MODES = ("drawn", "none", "every")


@dataclasses.dataclass(frozen=True)
class LeakShift:
    """A change of every simulated leak's parameters, for finite differences of a replay
    (:func:`.replay.leak_gradients`); each a float or one value per trace.

    Attributes
    ----------
    phi_rad : float or (n,) array_like
        Added to the angle.
    log_diameter : float or (n,) array_like
        Added to ``ln(diameter)``.
    position_m : float or (n,) array_like
        Added to the leak's axial position.
    """

    phi_rad: Any = 0.0
    log_diameter: Any = 0.0
    position_m: Any = 0.0

    def per_trace(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The three changes as (n,) float64 arrays."""
        out = []
        for name in ("phi_rad", "log_diameter", "position_m"):
            value = np.asarray(getattr(self, name), dtype=np.float64)
            if value.ndim > 1 or (value.ndim == 1 and value.size != n) or not np.all(np.isfinite(value)):
                raise ConfigError(f"LeakShift.{name} must be finite, a float or {n} values; got shape {value.shape}")
            out.append(np.broadcast_to(value, (n,)))
        return out[0], out[1], out[2]


def simulate_batch(
    params: SimulatorParams,
    sampling: SamplingParams,
    config: DatasetConfig,
    n: int,
    rng: np.random.Generator,
    leaks: str = "drawn",
    leak_shift: LeakShift | None = None,
    exact_forces: bool = False,
) -> dict[str, np.ndarray]:
    """Simulate ``n`` traces and return their fields (see ``FIELDS``), plus extras.

    Parameters
    ----------
    params, sampling, config
        The split's simulator parameters, sampling and dataset layout.
    n : int
        Traces.
    rng : numpy.random.Generator
        Every draw of the batch; the same state gives the same traces whatever ``leaks`` is.
    leaks : {"drawn", "none", "every"}
        Which leaks the pipe holds: those drawn for the leak traces (the dataset), none (every
        other feature and the whole pass unchanged), or a leak in every trace (the leak traces'
        own, and in each other trace the leak its row drew, at its feature position, beside
        its joint or deposit). ``"none"`` and ``"every"`` replay a split's passes with and
        without the leak (:mod:`.replay`); the labels stay those of the drawn traces.
    leak_shift : LeakShift, optional
        A change of every simulated leak's angle, diameter and position (the labels stay
        those drawn; ``truth`` is the changed leak's force).
    exact_forces : bool
        Return ``forces`` in float64, as simulated, not rounded to the stored float32 (for
        finite differences of replays).

    Returns
    -------
    dict
        Every field of ``FIELDS``, and ``feature_position`` (m), ``leak_position`` (m, where a
        leak was simulated; NaN elsewhere), ``joint_position`` (m, the
        joint a leak sits at; NaN for the others),
        ``position`` (n, L) (m), ``truth`` (n, L, 2) (N), the signed speed ``commands``
        (n, steps) (m/s), the ``start_speed`` (m/s) and the ``preroll`` (samples), which are not stored but let tests
        check the labels against the simulator.
    """
    if leaks not in LEAK_MODES:
        raise ConfigError(f"leaks={leaks!r}: expected one of {list(LEAK_MODES)}")
    w, s = config.window_samples, params.timing.samples_per_control_step
    length = w + (config.calls_per_trace - 1) * s
    steps = -(-(config.preroll_samples + length) // s)  # preroll rounded up to whole control steps
    preroll = steps * s - length
    ts = params.timing.sample_period_s
    d = draw_batch(params, sampling, n, rng, steps)
    kind, speed = d["kind"], d["speed"]
    event = w - 1 - d["phase_u"]
    x_feature = START_POSITION + speed * (preroll + event + 1 + d["delta"]) * ts
    vmax = params.robot.max_speed
    first_step = preroll // s
    commands = command_schedule(d, speed, steps, first_step, vmax)
    varying = d["profile"] != PROFILE_CONSTANT
    if varying.any():
        rows = np.flatnonzero(varying)
        timing, robot = params.timing, params.robot
        pos, vel = kinematics(
            START_POSITION,
            speed[rows],
            commands[rows],
            s,
            timing.substeps_per_sample,
            timing.substep_s,
            robot.speed_time_constant_s,
            robot.max_acceleration,
        )
        # A feature passed at (nearly) standstill makes no pulse (friction has not built up):
        # move its event to the robot's next sample at speed, else its last one before.
        moving = np.abs(vel[:, preroll:]) >= max(2.0 * params.contact.smoothing_speed, 0.5 * sampling.speed_range[0])
        e = event[rows]
        later = moving & (np.arange(length)[None, :] >= e[:, None])
        earlier = moving & (np.arange(length)[None, :] < e[:, None])
        e = np.where(
            moving[np.arange(rows.size), e],
            e,
            np.where(
                later.any(axis=1),
                np.argmax(later, axis=1),
                np.where(earlier.any(axis=1), length - 1 - np.argmax(earlier[:, ::-1], axis=1), e),
            ),
        )
        at, r = preroll + e, np.arange(rows.size)
        x_feature[rows] = pos[r, at] + d["delta"][rows] * vel[r, at] * ts
    band, approach = params.contact.band_length, params.contact.approach_length
    nan = np.full(n, np.nan)
    confounder_size = np.where(
        kind == KIND_JOINT, d["joint_size"], np.where(kind == KIND_DEPOSIT, d["deposit_size"], nan)
    )
    confounder_load = np.where(
        kind == KIND_JOINT, d["joint_load"], np.where(kind == KIND_DEPOSIT, d["deposit_load"], nan)
    )
    # Leaks at a joint (sampling.leaks_at_joints): the joint's bead is centred within half
    # its length of the leak, as in the environment (leakgym.scenario.draw_scenario).
    at_joint = d["at_joint"] & (kind == KIND_LEAK) if "at_joint" in d else np.zeros(n, dtype=bool)
    joint_position = np.full(n, np.nan)
    confounder_size = np.where(at_joint, d["joint_size"], confounder_size)
    confounder_load = np.where(at_joint, d["joint_load"], confounder_load)
    scenarios = []
    with_leak = np.full(n, leaks == "every") | ((kind == KIND_LEAK) & (leaks == "drawn"))
    d_phi, d_log_diameter, d_position = (leak_shift or LeakShift()).per_trace(n)
    for i in range(n):
        k = int(kind[i])
        rows = []
        if with_leak[i]:
            rows.append(
                feature_row(
                    FEATURE_LEAK,
                    x_feature[i] + d_position[i],
                    d["phi"][i] + d_phi[i],
                    d["diameter"][i] * math.exp(d_log_diameter[i]),
                    d["pressure"][i],
                    band,
                    approach,
                )
            )
        if at_joint[i]:
            joint_position[i] = x_feature[i] + d["joint_offset"][i] * d["joint_size"][i]  # size: bead length
            rows.append(
                feature_row(
                    FEATURE_JOINT,
                    joint_position[i],
                    d["joint_phi"][i],
                    d["joint_size"][i],
                    d["joint_load"][i],
                    band,
                    approach,
                )
            )
        if k in (KIND_JOINT, KIND_DEPOSIT):
            rows.append(
                feature_row(
                    FEATURE_JOINT if k == KIND_JOINT else FEATURE_DEPOSIT,
                    x_feature[i],
                    d["phi"][i],
                    confounder_size[i],
                    confounder_load[i],
                    band,
                    approach,
                )
            )
        scenarios.append(_scenario(d, i, np.stack(rows) if rows else None))
    # Speed changes: a new command at a step inside the trace (never in the preroll).
    change_step = first_step + np.minimum(
        (d["change_fraction"] * (steps - first_step)).astype(np.int64), steps - first_step - 1
    )
    new_speed = np.where(d["change_reverse"], -np.sign(speed), np.sign(speed)) * d["change_speed"]
    changing = kind == KIND_SPEED_CHANGE

    sim = BatchSimulator(params, n, samples_per_step=s)
    for i, scenario in enumerate(scenarios):
        sim.load(i, scenario, position=START_POSITION, speed=float(speed[i]))
    forces, kin, truth = (np.empty((n, length, 2)) for _ in range(3))
    for step in range(steps):
        out = sim.step(np.where(changing & (step >= change_step), new_speed, commands[:, step]) / vmax)
        start = step * s - preroll  # trace index of this step's first sample
        lo = max(start, 0)
        if start + s > 0:
            forces[:, lo : start + s] = out.forces[:, lo - start :]
            kin[:, lo : start + s] = out.kinematics[:, lo - start :]
            truth[:, lo : start + s] = out.truth[:, lo - start :]
    has_feature = np.isin(kind, (KIND_LEAK, KIND_JOINT, KIND_DEPOSIT))
    nearest = np.argmin(np.abs(kin[..., 0] - x_feature[:, None]), axis=1)
    leak = kind == KIND_LEAK
    out: dict[str, np.ndarray] = dict(
        forces=forces if exact_forces else forces.astype(np.float32),
        speed=kin[..., 1].astype(np.float32),
        pressure=d["pressure"].astype(np.float32),
        direction=d["direction"],
        kind=kind,
        profile=d["profile"],
        leak=leak,
        event_sample=np.where(has_feature, nearest, -1).astype(np.int16),
        phi=np.where(leak, d["phi"], np.nan).astype(np.float32),
        diameter=np.where(leak, d["diameter"], np.nan).astype(np.float32),
        fz_peak=np.abs(truth[..., 0]).max(axis=1).astype(np.float32),
        other_fz_peak=np.abs(truth[..., 1]).max(axis=1).astype(np.float32),
        confounder_size=confounder_size.astype(np.float32),
        confounder_load=confounder_load.astype(np.float32),
        feature_position=np.where(has_feature, x_feature, np.nan),
        leak_position=np.where(with_leak, x_feature, np.nan),
        position=kin[..., 0],
        truth=truth,
        joint_position=joint_position,
        commands=np.where(
            changing[:, None] & (np.arange(steps)[None, :] >= change_step[:, None]), new_speed[:, None], commands
        ),
        start_speed=speed,
        preroll=preroll,
    )
    return out


def generate_dataset(
    config: DatasetConfig | Mapping[str, Any] | str | os.PathLike,
    out_dir: str | os.PathLike,
    seed: int,
    progress: bool = True,
    overwrite: bool = False,
    callback: Callable[[str, int, int], None] | None = None,
    map_batches: Callable[[Callable, list[tuple]], Iterable[dict]] | None = None,
) -> dict[str, Any]:
    """Generate every split of ``config`` into the dataset directory ``out_dir``.

    Parameters
    ----------
    config : DatasetConfig, mapping or YAML path
    out_dir : path
        Created atomically: nothing appears there until the whole dataset is written.
    seed : int
        The same seed and config give byte-identical files.
    progress : bool
        Show a tqdm progress bar (traces).
    overwrite : bool
        Replace an existing ``out_dir`` (only once the new dataset is complete).
    callback : callable, optional
        ``callback(split, traces_written, split_traces)`` after each chunk is written.
    map_batches : callable, optional
        ``map_batches(simulate_task, tasks)`` returning the results in task order, to run the
        batches elsewhere (``train.py dataset --workers K`` passes a Ray or process-pool map).
        The files are byte-identical to a one-process run whatever it is.

    Returns
    -------
    dict
        The manifest (also written to ``out_dir/manifest.json``), plus the run's wall time
        under the key ``"_elapsed_s"`` (not stored: the files must not depend on it).
    """
    from ..progress import progress_bar

    config = dataset_config(config)
    check_consistent_rates(config)
    seed = require_int("seed", seed, minimum=0)
    out_dir = Path(out_dir)
    started = time.perf_counter()
    total = sum(spec.traces for spec in config.splits.values())
    manifest: dict[str, Any] = {
        "format": FORMAT,
        "leakgym_version": __version__,
        "provenance": provenance(env_id_for_version(config.env_version), config.simulator_params(None)),
        "seed": seed,
        "config": config.to_dict(),
        "kinds": list(KIND_NAMES),
        "fields": {},
        "splits": {},
    }
    with (
        staging_directory(out_dir, overwrite) as staging,
        progress_bar(total, desc="dataset", unit="trace", enabled=progress) as bar,
    ):
        for split, spec in config.splits.items():
            params = config.split_params(split)[0]
            length = config.trace_samples(split)
            fields = FIELDS
            (staging / split).mkdir()
            writers = {}
            try:
                for name, (dtype, shape, unit, description) in fields.items():
                    full = (spec.traces, *[length if dim == "L" else dim for dim in shape])
                    writers[name] = NpyAppender(staging / split / f"{name}.npy", dtype, full)
                    manifest["fields"][name] = {
                        "dtype": dtype,
                        "shape": ["N", *shape],
                        "unit": unit,
                        "description": description,
                    }
                tasks = split_tasks(config, seed, split)
                _, scales, spreads = split_factors(config, seed, split)
                written = 0
                bar.set_postfix_str(split)
                # Batches are independent streams (_batch_rng), so they may run anywhere in any
                # order; appending them in batch order keeps the bytes of a one-process run.
                for start in range(0, len(tasks), BATCHES_IN_FLIGHT):
                    wave = tasks[start : start + BATCHES_IN_FLIGHT]
                    results = (
                        map_batches(simulate_task, wave)
                        if map_batches is not None
                        else (simulate_task(*task) for task in wave)
                    )
                    for (_, _, _, n, *_), data in zip(wave, results):
                        for name, writer in writers.items():
                            writer.append(data[name])
                        written += n
                        bar.update(n)
                        if callback is not None:
                            callback(split, written, spec.traces)
                files = {}
                for name, writer in writers.items():
                    digest = writer.close()
                    files[name] = {
                        "path": f"{split}/{name}.npy",
                        "sha256": digest,
                        "dtype": fields[name][0],
                        "shape": list(writer.shape),
                    }
            except BaseException:
                for writer in writers.values():
                    writer.abort()
                raise
            counts = {}
            kind_counts = np.bincount(np.load(staging / split / "kind.npy", mmap_mode="r"), minlength=len(KIND_NAMES))
            for k, name in enumerate(KIND_NAMES):
                counts[name] = int(kind_counts[k])
            manifest["splits"][split] = {
                "traces": spec.traces,
                "kind_counts": counts,
                "files": files,
                "layout": {
                    "window_samples": config.window_samples,
                    "stride": params.timing.samples_per_control_step,
                    "calls": config.calls_per_trace,
                    "trace_samples": length,
                },
                "simulator": to_dict(params),
                **({} if scales is None else {"batch_noise_scales": [float(x) for x in scales]}),
                **({} if spreads is None else {"batch_drum_variations": [float(x) for x in spreads]}),
            }
        any_params = config.simulator_params(None)
        manifest["layout"] = {
            "window_samples": config.window_samples,
            "calls": config.calls_per_trace,
            "sample_rate_hz": any_params.timing.sample_rate_hz,
            "stride": any_params.timing.samples_per_control_step,
        }
        write_manifest(staging, manifest)
    result = dict(manifest)
    result["_elapsed_s"] = time.perf_counter() - started
    return result


def check_consistent_rates(config: DatasetConfig) -> None:
    """All splits must share the sensor rate and control step (one detector reads them all)."""
    rates = {
        split: (config.simulator_params(split).timing.sample_rate_hz, config.stride(split)) for split in config.splits
    }
    if len(set(rates.values())) > 1:
        raise ConfigError(f"splits differ in timing.sample_rate_hz / samples_per_control_step: {rates}")
