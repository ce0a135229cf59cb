"""Controlled simulator runs for estimation work: windows of one leak pass at constant speed.

It also evaluates the core force law (Eq. 1-2) for a leak's pulse shape (``leak_force_shape``),
which sets the reconstructor's reference pulse and the pressure behind a requested peak force.

Calibration of the reconstructor (leak-free windows), the Cramér-Rao bound (noise-free
windows under parameter perturbations) and the tests all need the same thing: the actual
batched simulator (``leakgym.simulator.BatchSimulator``), a pipe with at most one leak, a robot
held at constant speed, and a window of ``W`` sensor samples cut so that the membrane centre is
over the hole at a chosen sample. This module builds those scenarios with the core's own
``Scenario`` and ``feature_row`` and runs them; it re-derives no physics.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..physics import contact
from ..physics.contact import FEATURE_COLUMNS, FEATURE_LEAK
from ..physics.drum_params import LumpedDrum
from ..scenario import Scenario, feature_row
from ..simulator import BatchSimulator, SimulatorParams
from ..config.checks import ConfigError

# Leak position in the synthetic section, m: far from the wall at s = 0 so that any speed
# and settling time fits in front of it.
_LEAK_POSITION = 50.0
_SECTION_LENGTH = 100.0


@dataclass(frozen=True)
class PassWindows:
    """Windows of simulated passes, each of ``W`` sensor samples, oldest first.

    Attributes
    ----------
    forces : (P, W, 2)
        Sensor readings y1, y2, N.
    speed : (P, W)
        Robot speed, m/s.
    position : (P, W)
        Robot (band-centre) position, m.
    leak_fz : (P, W)
        True tangential leak force, N (signed, from the simulator's truth channel).
    event_sample : (P,) int
        Index at which the band centre passes the hole (nominal; -1 for leak-free rows).
    """

    forces: np.ndarray
    speed: np.ndarray
    position: np.ndarray
    leak_fz: np.ndarray
    event_sample: np.ndarray


def leak_force_shape(
    params: SimulatorParams, diameter: float, speed: float, before: float | None = None, after: float | None = None
) -> tuple[float, float]:
    """Peak normal force per unit pressure and the pulse's effective length, from Eq. 1.

    Evaluates the core force law ``physics.contact.leak_normal_force`` (with the approach
    suction and the seal efficiency of ``params.contact``) on a fine grid of band offsets,
    for travel at ``|speed|`` (the shape is the same both ways).

    Parameters
    ----------
    before, after : float, optional
        Integrate only from ``before`` m before the band centre reaches the hole to
        ``after`` m past it (default: the leak's whole reach).

    Returns
    -------
    peak_area : float
        ``max_s F_n(s) / dp``, m^2 (``A_hole * eta`` when the hole fits in the band).
    effective_length : float
        ``L = int F_n ds / max F_n`` over the chosen span, m: the tangential impulse in
        space is ``int F_z ds = F_peak L``.
    """
    c = params.contact
    reach = float(contact.feature_reach(np.asarray(FEATURE_LEAK), diameter, c.band_length, c.approach_length))
    # Forward travel: the offset s - x_leak grows with time and is negative while approaching.
    offset = np.linspace(-reach, reach, 8001)
    normal = contact.leak_normal_force(offset, abs(speed), diameter, 1.0, *c.leak_force_args())
    peak = float(np.max(normal))
    span = (offset >= -(reach if before is None else before)) & (offset <= (reach if after is None else after))
    return peak, float(np.trapezoid(np.where(span, normal, 0.0), offset) / peak)


def pressure_for_peak_force(params: SimulatorParams, fz_peak, diameter, speed) -> np.ndarray:
    """Line pressure (Pa) at which a leak of ``diameter`` passed at ``speed`` peaks at ``fz_peak``.

    ``F_z,peak = mu max_s F_n(s) = mu dp max_s A(s) eta`` (Eq. 1-2). With the speed seal law
    (v0) ``eta`` does not depend on ``dp``, so ``dp = F_z,peak / (mu max_s A eta)``. With the
    dwell seal law (v1, ``contact.seal_model = "dwell"``) the kernel uses
    ``eta = 1 - exp(-(d / |v|) / tau_m(dp))`` instead, which grows with ``dp``; ``dp eta(dp)``
    is increasing, and is solved for by bisection in ``ln dp``.
    """
    fz_peak, diameter, speed = np.broadcast_arrays(
        *(np.asarray(v, dtype=np.float64) for v in (fz_peak, diameter, speed))
    )
    out = np.empty(fz_peak.shape)
    c = params.contact
    mu = c.friction_coefficient
    dwell = c.seal_model == "dwell" and c.seal_loss
    # The suction area with eta = 1 (the seal law is applied below).
    unsealed = dataclasses.replace(params, contact=dataclasses.replace(c, seal_loss=False)) if dwell else params
    for i in np.ndindex(fz_peak.shape):
        area = leak_force_shape(unsealed, float(diameter[i]), float(speed[i]))[0]
        if not dwell:
            out[i] = fz_peak[i] / (mu * area)
            continue
        target = fz_peak[i] / (mu * area)  # = dp eta(dp)
        lo, hi = math.log(max(target, 1e-12)), math.log(max(target, 1e-12)) + 40.0  # eta <= 1: dp >= target
        for _ in range(80):
            mid = 0.5 * (lo + hi)
            dp = math.exp(mid)
            eta = contact.dwell_seal_efficiency(
                float(speed[i]),
                float(diameter[i]),
                dp,
                c.seal_time_constant_s,
                c.seal_pressure_ref_bar * 1e5,
                c.seal_pressure_exponent,
            )
            lo, hi = (mid, hi) if dp * eta < target else (lo, mid)
        out[i] = math.exp(0.5 * (lo + hi))
    return out


def simulate_passes(
    params: SimulatorParams,
    speed,
    window_samples: int,
    *,
    phi=None,
    diameter=None,
    pressure=None,
    event_sample=None,
    event_shift_s=None,
    noise_keys=None,
    vibration_phase=None,
    drum: LumpedDrum | None = None,
    settle_samples: int = 200,
    windows_per_pass: int = 1,
) -> PassWindows:
    """Run P robots at constant speed past at most one leak each and cut windows.

    Parameters
    ----------
    params : SimulatorParams
        The simulation (noise, sensor, contact, drum as configured there).
    speed : (P,) float
        Constant speed of each robot, m/s, ``0 < |v| <= params.robot.max_speed``.
    window_samples : int
        W.
    phi, diameter, pressure : (P,) float, optional
        Leak angle (rad), hole diameter (m) and line pressure (Pa). ``diameter=None`` gives
        leak-free passes (``pressure`` then only fills the scenario; default 1 bar).
    event_sample : (P,) int, optional
        Sample of the (first) window at which the band centre is over the hole; default W // 2.
    event_shift_s : (P,) float, optional
        Extra delay of the event, s (a sub-sample time shift, for derivatives in time).
    noise_keys : (P,) int, optional
        Noise keys of the counter-based generator (default ``0..P-1``).
    vibration_phase : (P,) float, optional
        Initial vibration phase, rad (default 0).
    drum : LumpedDrum, optional
        Batch of P drums (default: ``params.drum`` for every row).
    settle_samples : int
        Samples simulated before the first window, beyond any needed to start clear of the
        leak, so that noise states reach their stationary level.
    windows_per_pass : int
        Consecutive, non-overlapping windows cut from each pass (leak-free calibration).

    Returns
    -------
    PassWindows
        Rows ordered pass-major: window ``j`` of pass ``i`` is row ``i * windows_per_pass + j``.
    """
    speed = np.atleast_1d(np.asarray(speed, dtype=np.float64))
    p = speed.size
    if speed.ndim != 1 or not np.all(np.isfinite(speed)) or np.any(speed == 0.0):
        raise ConfigError(f"speed must be a 1-D array of finite non-zero speeds, got {speed!r}")
    vmax = params.robot.max_speed
    if np.any(np.abs(speed) > vmax):
        raise ConfigError(f"speed must satisfy |speed| <= robot.max_speed={vmax}, got max {np.abs(speed).max()}")

    def column(name, value, default):
        value = np.broadcast_to(np.asarray(default if value is None else value, dtype=np.float64), (p,))
        if not np.all(np.isfinite(value)):
            raise ConfigError(f"{name} must be finite, got {value!r}")
        return value

    leak = diameter is not None
    phi = column("phi", phi, 0.0)
    diameter = column("diameter", diameter, 1e-3)
    pressure = column("pressure", pressure, 1e5)
    shift = column("event_shift_s", event_shift_s, 0.0)
    phase = column("vibration_phase", vibration_phase, 0.0)
    event = np.broadcast_to(
        np.asarray(window_samples // 2 if event_sample is None else event_sample, dtype=np.int64), (p,)
    )
    keys = np.arange(p) if noise_keys is None else np.broadcast_to(np.asarray(noise_keys), (p,))
    if drum is None:
        drum = params.drum.lumped()
    drum_rows = drum.packed()
    if drum_rows.shape[0] not in (1, p):
        raise ConfigError(f"drum must hold 1 or {p} drums, got {drum_rows.shape[0]}")
    dt = params.timing.sample_period_s
    c = params.contact
    reach = np.asarray(contact.feature_reach(np.asarray(FEATURE_LEAK), diameter, c.band_length, c.approach_length))
    # Samples before the window: settling, and enough to start outside the leak's reach.
    clear = np.ceil(reach / (np.abs(speed) * dt)).astype(np.int64) - event + 2
    lead = settle_samples + np.maximum(clear, 0) if leak else np.full(p, settle_samples)
    total = int(lead.max()) + windows_per_pass * window_samples
    sim = BatchSimulator(params, p, samples_per_step=total)
    for i in range(p):
        if leak:
            rows = feature_row(
                FEATURE_LEAK,
                _LEAK_POSITION,
                float(phi[i]),
                float(diameter[i]),
                float(pressure[i]),
                c.band_length,
                c.approach_length,
            )[None]
        else:
            rows = np.zeros((1, FEATURE_COLUMNS))
        scenario = Scenario(
            rows,
            np.zeros(0),
            float(pressure[i]),
            drum.take(i if drum_rows.shape[0] > 1 else 0),
            int(keys[i]),
            float(phase[i]),
            _SECTION_LENGTH,
        )
        # Sample j ends at start + v dt (j + 1); the event sample of the first window is
        # lead + event, delayed by ``shift``.
        start = _LEAK_POSITION - speed[i] * (dt * (lead[i] + event[i] + 1) + shift[i])
        sim.load(i, scenario, position=float(start), speed=float(speed[i]))
    out = sim.step(speed / vmax)
    index = lead[:, None] + np.arange(windows_per_pass * window_samples)[None, :]
    rows = np.arange(p)[:, None]

    def cut(a):
        a = a[rows, index]
        return a.reshape((p * windows_per_pass, window_samples) + a.shape[2:])

    event_out = (
        np.where(np.arange(windows_per_pass)[None, :] == 0, event[:, None], -1)
        if leak
        else np.full((p, windows_per_pass), -1)
    )
    return PassWindows(
        cut(out.forces),
        cut(out.kinematics[..., 1]),
        cut(out.kinematics[..., 0]),
        cut(out.truth[..., 0]),
        event_out.reshape(-1).astype(np.int64),
    )
