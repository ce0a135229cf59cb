"""Drum parameters: geometry, springs, inertia, the Table I calibration and batched draws.

The paper's drum (Sec. III) is a gimballed rigid body on ``n`` springs and dashpots at
points ``K_i`` (radius ``r_i``, angle ``kappa_i``). Everything the equations of motion need
reduces to a handful of weighted sums over the springs, computed here once:

.. math::

    K_{ss} = \\sum_i k_i r_i^2 \\sin^2\\kappa_i, \\quad
    K_{sc} = \\sum_i k_i r_i^2 \\sin\\kappa_i\\cos\\kappa_i, \\quad
    K_{cc} = \\sum_i k_i r_i^2 \\cos^2\\kappa_i

and the same with the dashpot strengths ``b_i`` (``B_ss``, ``B_sc``, ``B_cc``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .linear import is_input_observable, is_observable, linear_model
from ..config.checks import (
    NONNEGATIVE,
    POSITIVE,
    Check,
    ConfigError,
    checked,
    require_finite,
    require_nonnegative,
    require_positive,
    stored,
    validate,
)

# Table I of the paper and the prototype's published geometry (Sec. III-B, IV-A).
PAPER_SPRING_STIFFNESS = 1.49e3  # N/m (1.49 N/mm)
PAPER_SPRING_RADIUS_M = 17.5e-3
PAPER_WN_THETA = 159.42  # rad/s
PAPER_ZETA_THETA = 0.077
PAPER_WN_PSI = 146.63  # rad/s
PAPER_ZETA_PSI = 0.118
PAPER_SPRING_ANGLES = (math.pi / 4, 3 * math.pi / 4, 5 * math.pi / 4, 7 * math.pi / 4)  # Eq. 24
PAPER_SENSOR_ANGLES = (math.pi / 4, 3 * math.pi / 4)  # alpha, beta
# Modelling choice: the lever arm R of Fz (Eq. 7) is the membrane radius in a 100 mm ID pipe.
DEFAULT_MEMBRANE_RADIUS_M = 0.05

# Order of the packed lumped-parameter columns used by the compiled kernel.
LUMPED_FIELDS = (
    "k_ss",
    "k_sc",
    "k_cc",
    "b_ss",
    "b_sc",
    "b_cc",
    "inertia_xx",
    "inertia_yy",
    "bearing_damping_theta",
    "bearing_damping_psi",
    "sensor1_sin_gain",
    "sensor1_cos_gain",
    "sensor2_sin_gain",
    "sensor2_cos_gain",
    "lever_arm",
)
# Column of each field in that table, and D_SIZE the table's width: written out so that grep, an
# IDE and a linter see them; tests/test_packing.py checks them against packing.column_indices.
D_K_SS = 0
D_K_SC = 1
D_K_CC = 2
D_B_SS = 3
D_B_SC = 4
D_B_CC = 5
D_INERTIA_XX = 6
D_INERTIA_YY = 7
D_BEARING_DAMPING_THETA = 8
D_BEARING_DAMPING_PSI = 9
D_SENSOR1_SIN_GAIN = 10
D_SENSOR1_COS_GAIN = 11
D_SENSOR2_SIN_GAIN = 12
D_SENSOR2_COS_GAIN = 13
D_LEVER_ARM = 14
D_SIZE = 15


def _as_tuple(name: str, values, n: int | None = None) -> tuple[float, ...]:
    if isinstance(values, (int, float)) and not isinstance(values, bool):
        if n is None:
            raise ConfigError(f"{name} must be a list, got {values!r}")
        values = (values,) * n
    if not isinstance(values, (tuple, list)) or len(values) == 0:
        raise ConfigError(f"{name} must be a non-empty list of numbers, got {values!r}")
    if n is not None and len(values) != n:
        raise ConfigError(f"{name} must have {n} entries (one per spring), got {len(values)}: {values!r}")
    return tuple(require_finite(f"{name}[{i}]", v) for i, v in enumerate(values))


def _sensor_angles(name: str, values) -> tuple[float, float]:
    sensors = _as_tuple(name, values)
    if len(sensors) != 2:
        raise ConfigError(f"{name} must have 2 entries (alpha, beta), got {sensors!r}")
    return sensors


@dataclass(frozen=True)
class DrumParams:
    """Physical parameters of the gimballed drum (paper Sec. III, Eq. 3-13, 21-24).

    SI units unless a field name says otherwise. Per-spring fields are tuples with one entry
    per spring; a scalar is broadcast to all springs.

    Parameters
    ----------
    spring_angles_rad : tuple of float
        Angles ``kappa_i`` of the spring/dashpot points ``K_i`` about z (Eq. 4, 24).
    spring_radii : tuple of float
        Distances ``r_i`` of the points ``K_i`` from the gimbal centre G, m.
    spring_stiffness : tuple of float
        Spring constants ``k_i``, N/m.
    spring_damping : tuple of float
        Dashpot strengths ``b_i`` parallel to each spring, N s/m.
    inertia_xx, inertia_yy : float
        Moments of inertia about x and y, kg m^2.
    bearing_damping_theta, bearing_damping_psi : float
        Viscous gimbal bearing damping on theta and psi, N m s (a modelling choice beyond
        the paper; see ``paper()``).
    sensor_angles_rad : tuple of float
        Sensor angles ``(alpha, beta)`` (Eq. 13).
    sensor_radius : float
        Distance of the sensors from G, m.
    sensor_stiffness : float
        Stiffness of the spring behind each sensor, N/m (the ``k`` of Eq. 13).
    membrane_radius : float
        Lever arm ``R`` of the tangential leak force about G (Eq. 7), m.
    require_observable : bool
        If true (default), sensor angles that make the linear model unobservable are refused.
    """

    spring_angles_rad: tuple[float, ...] = checked(PAPER_SPRING_ANGLES, Check(_as_tuple, store=True))
    spring_radii: tuple[float, ...] = (PAPER_SPRING_RADIUS_M,) * 4
    spring_stiffness: tuple[float, ...] = (PAPER_SPRING_STIFFNESS,) * 4
    spring_damping: tuple[float, ...] = (0.0,) * 4
    inertia_xx: float = checked(1.0, stored(POSITIVE))
    inertia_yy: float = checked(1.0, stored(POSITIVE))
    bearing_damping_theta: float = checked(0.0, stored(NONNEGATIVE))
    bearing_damping_psi: float = checked(0.0, stored(NONNEGATIVE))
    sensor_angles_rad: tuple[float, ...] = checked(PAPER_SENSOR_ANGLES, Check(_sensor_angles, store=True))
    sensor_radius: float = checked(PAPER_SPRING_RADIUS_M, stored(POSITIVE))
    sensor_stiffness: float = checked(PAPER_SPRING_STIFFNESS, stored(POSITIVE))
    membrane_radius: float = checked(DEFAULT_MEMBRANE_RADIUS_M, stored(POSITIVE))
    require_observable: bool = True

    def __post_init__(self) -> None:
        validate(self)
        angles = self.spring_angles_rad
        for name, check in (  # one entry per spring: their count is the angles'
            ("spring_radii", require_positive),
            ("spring_stiffness", require_positive),
            ("spring_damping", require_nonnegative),
        ):
            values = _as_tuple(f"DrumParams.{name}", getattr(self, name), len(angles))
            object.__setattr__(self, name, tuple(check(f"DrumParams.{name}[{i}]", v) for i, v in enumerate(values)))
        if self.k_ss * self.k_cc - self.k_sc**2 <= 1e-12 * (self.k_ss + self.k_cc) ** 2:
            raise ConfigError(
                f"spring_angles_rad={angles!r} give a singular stiffness matrix: the drum has no "
                "restoring torque about some axis"
            )
        if self.require_observable:
            a, b, c = linear_model(self)
            if not (is_observable(a, c) and is_input_observable(a, b, c)):
                raise ConfigError(
                    f"sensor_angles_rad={self.sensor_angles_rad!r} make the leak torque unobservable from the two "
                    "sensors (the Observability Rule needs beta != alpha + m*pi); pass "
                    "require_observable=False to allow it"
                )

    # -- calibration -------------------------------------------------------------------
    @classmethod
    def paper(cls, **overrides) -> "DrumParams":
        """The prototype calibrated to Table I (``docs/physics.md``, Sec. 4).

        Inertias follow from the identified natural frequencies,
        ``I_xx = K_ss / wn1^2`` and ``I_yy = K_cc / wn2^2``. Four identical dashpots cannot
        give the two axes different damping when ``S_ss = S_cc``, so the common dashpot sets
        theta's damping, ``b = 2 zeta1 wn1 I_xx / (S_ss r^2)``, and a psi gimbal bearing
        supplies the rest, ``c_psi = 2 zeta2 wn2 I_yy - b r^2 S_cc``.
        """
        angles = np.asarray(PAPER_SPRING_ANGLES)
        r, k = PAPER_SPRING_RADIUS_M, PAPER_SPRING_STIFFNESS
        s_ss = float(np.sum(np.sin(angles) ** 2))
        s_cc = float(np.sum(np.cos(angles) ** 2))
        inertia_xx = s_ss * k * r**2 / PAPER_WN_THETA**2
        inertia_yy = s_cc * k * r**2 / PAPER_WN_PSI**2
        b = 2.0 * PAPER_ZETA_THETA * PAPER_WN_THETA * inertia_xx / (s_ss * r**2)
        c_psi = 2.0 * PAPER_ZETA_PSI * PAPER_WN_PSI * inertia_yy - b * r**2 * s_cc
        base = dict(
            spring_angles_rad=PAPER_SPRING_ANGLES,
            spring_radii=(r,) * 4,
            spring_stiffness=(k,) * 4,
            spring_damping=(b,) * 4,
            inertia_xx=inertia_xx,
            inertia_yy=inertia_yy,
            bearing_damping_theta=0.0,
            bearing_damping_psi=c_psi,
            sensor_angles_rad=PAPER_SENSOR_ANGLES,
            sensor_radius=r,
            sensor_stiffness=k,
        )
        base.update(overrides)
        return cls(**base)

    def replace(self, **changes) -> "DrumParams":
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    # -- derived quantities ------------------------------------------------------------
    def _weighted(self, weights, f) -> float:
        kappa = np.asarray(self.spring_angles_rad)
        r = np.asarray(self.spring_radii)
        return float(np.sum(np.asarray(weights) * r**2 * f(kappa)))

    @property
    def n_springs(self) -> int:
        return len(self.spring_angles_rad)

    @property
    def k_ss(self) -> float:
        """``sum k_i r_i^2 sin^2 kappa_i``, N m/rad."""
        return self._weighted(self.spring_stiffness, lambda a: np.sin(a) ** 2)

    @property
    def k_sc(self) -> float:
        """``sum k_i r_i^2 sin kappa_i cos kappa_i``, N m/rad."""
        return self._weighted(self.spring_stiffness, lambda a: np.sin(a) * np.cos(a))

    @property
    def k_cc(self) -> float:
        """``sum k_i r_i^2 cos^2 kappa_i``, N m/rad."""
        return self._weighted(self.spring_stiffness, lambda a: np.cos(a) ** 2)

    @property
    def b_ss(self) -> float:
        """``sum b_i r_i^2 sin^2 kappa_i``, N m s/rad."""
        return self._weighted(self.spring_damping, lambda a: np.sin(a) ** 2)

    @property
    def b_sc(self) -> float:
        """``sum b_i r_i^2 sin kappa_i cos kappa_i``, N m s/rad."""
        return self._weighted(self.spring_damping, lambda a: np.sin(a) * np.cos(a))

    @property
    def b_cc(self) -> float:
        """``sum b_i r_i^2 cos^2 kappa_i``, N m s/rad."""
        return self._weighted(self.spring_damping, lambda a: np.cos(a) ** 2)

    @property
    def natural_frequencies(self) -> tuple[float, float]:
        """Undamped natural frequencies ``(wn_theta, wn_psi)`` of the uncoupled axes, rad/s."""
        return (math.sqrt(self.k_ss / self.inertia_xx), math.sqrt(self.k_cc / self.inertia_yy))

    @property
    def damping_ratios(self) -> tuple[float, float]:
        """Damping ratios ``(zeta_theta, zeta_psi)`` of the uncoupled axes."""
        c_theta = self.b_ss + self.bearing_damping_theta
        c_psi = self.b_cc + self.bearing_damping_psi
        return (
            c_theta / (2.0 * math.sqrt(self.k_ss * self.inertia_xx)),
            c_psi / (2.0 * math.sqrt(self.k_cc * self.inertia_yy)),
        )

    def lumped(self) -> "LumpedDrum":
        """The per-detector sums the equations of motion use, as a batch of one."""
        return LumpedDrum.from_params([self])


@dataclass(frozen=True)
class LumpedDrum:
    """Batched lumped drum parameters: each field is a float64 array of shape (N,).

    This is what the pure physics functions and the compiled kernel consume. Build it from
    one or more :class:`DrumParams` (``from_params``) or draw a randomised batch
    (``randomized``). ``sensorJ_sin_gain = k r sin(a_J)`` and ``sensorJ_cos_gain =
    k r cos(a_J)`` are the coefficients of Eq. 13.
    """

    k_ss: np.ndarray
    k_sc: np.ndarray
    k_cc: np.ndarray
    b_ss: np.ndarray
    b_sc: np.ndarray
    b_cc: np.ndarray
    inertia_xx: np.ndarray
    inertia_yy: np.ndarray
    bearing_damping_theta: np.ndarray
    bearing_damping_psi: np.ndarray
    sensor1_sin_gain: np.ndarray
    sensor1_cos_gain: np.ndarray
    sensor2_sin_gain: np.ndarray
    sensor2_cos_gain: np.ndarray
    lever_arm: np.ndarray

    @classmethod
    def from_params(cls, params_list) -> "LumpedDrum":
        """Stack the lumped sums of a sequence of :class:`DrumParams`."""
        rows = []
        for p in params_list:
            gain = p.sensor_stiffness * p.sensor_radius
            a, b = p.sensor_angles_rad
            rows.append(
                (
                    p.k_ss,
                    p.k_sc,
                    p.k_cc,
                    p.b_ss,
                    p.b_sc,
                    p.b_cc,
                    p.inertia_xx,
                    p.inertia_yy,
                    p.bearing_damping_theta,
                    p.bearing_damping_psi,
                    gain * math.sin(a),
                    gain * math.cos(a),
                    gain * math.sin(b),
                    gain * math.cos(b),
                    p.membrane_radius,
                )
            )
        table = np.asarray(rows, dtype=np.float64)
        return cls(**{name: table[:, j].copy() for j, name in enumerate(LUMPED_FIELDS)})

    @classmethod
    def randomized(cls, base: DrumParams, n: int, rng: np.random.Generator, relative_std: float) -> "LumpedDrum":
        """Draw ``n`` drums around ``base``: every spring's k and b, both inertias, the bearing
        damping and the two sensor gains get independent log-normal factors
        ``exp(relative_std * N(0, 1))`` (a modelling choice: manufacturing spread). Spring
        angles and radii, sensor angles and the lever arm are kept at ``base``'s values."""
        if relative_std == 0.0:
            return cls.from_params([base] * n)
        ns = base.n_springs
        kappa = np.asarray(base.spring_angles_rad)
        r2 = np.asarray(base.spring_radii) ** 2
        k = np.asarray(base.spring_stiffness) * np.exp(relative_std * rng.standard_normal((n, ns)))
        b = np.asarray(base.spring_damping) * np.exp(relative_std * rng.standard_normal((n, ns)))
        scalars = np.exp(relative_std * rng.standard_normal((n, 6)))
        s, c = np.sin(kappa), np.cos(kappa)
        gain = base.sensor_stiffness * base.sensor_radius * scalars[:, 4:6]
        alpha, beta = base.sensor_angles_rad
        return cls(
            k_ss=(k * r2 * s * s).sum(axis=1),
            k_sc=(k * r2 * s * c).sum(axis=1),
            k_cc=(k * r2 * c * c).sum(axis=1),
            b_ss=(b * r2 * s * s).sum(axis=1),
            b_sc=(b * r2 * s * c).sum(axis=1),
            b_cc=(b * r2 * c * c).sum(axis=1),
            inertia_xx=base.inertia_xx * scalars[:, 0],
            inertia_yy=base.inertia_yy * scalars[:, 1],
            bearing_damping_theta=base.bearing_damping_theta * scalars[:, 2],
            bearing_damping_psi=base.bearing_damping_psi * scalars[:, 3],
            sensor1_sin_gain=gain[:, 0] * math.sin(alpha),
            sensor1_cos_gain=gain[:, 0] * math.cos(alpha),
            sensor2_sin_gain=gain[:, 1] * math.sin(beta),
            sensor2_cos_gain=gain[:, 1] * math.cos(beta),
            lever_arm=np.full(n, base.membrane_radius),
        )

    @property
    def n(self) -> int:
        return int(self.k_ss.shape[0])

    def packed(self) -> np.ndarray:
        """(N, len(LUMPED_FIELDS)) contiguous float64 table for the compiled kernel."""
        return np.ascontiguousarray(np.stack([getattr(self, f) for f in LUMPED_FIELDS], axis=1))

    def take(self, index) -> "LumpedDrum":
        """The sub-batch at ``index`` (an int array or slice)."""
        return LumpedDrum(**{f: np.atleast_1d(getattr(self, f)[index]).copy() for f in LUMPED_FIELDS})

    @staticmethod
    def concatenate(parts) -> "LumpedDrum":
        return LumpedDrum(**{f: np.concatenate([getattr(p, f) for p in parts]) for f in LUMPED_FIELDS})


def as_lumped(params) -> LumpedDrum:
    """Accept a :class:`DrumParams` or a :class:`LumpedDrum`."""
    if isinstance(params, LumpedDrum):
        return params
    if isinstance(params, DrumParams):
        return params.lumped()
    raise TypeError(f"params must be DrumParams or LumpedDrum, got {type(params).__name__}")
