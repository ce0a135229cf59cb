"""Analysis of the paper's Observability Rule: which criterion ``beta != alpha + m pi`` follows.

A sweep of the second sensor's angle over the linear model of :mod:`.linear` (Eq. 19-23),
evaluated for controllability, state observability and input observability, on the given
drum and on a symmetric copy of it, with a plain-text report of what the numbers say.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .drum_params import DrumParams
from .linear import is_controllable, is_input_observable, is_observable, linear_model, output_rows


@dataclass(frozen=True)
class RuleCase:
    """Observability of one drum over a sweep of the second sensor's angle ``beta``.

    Attributes
    ----------
    name : str
        Short name of the drum ("calibrated", "symmetric").
    description : str
        What distinguishes it.
    params : DrumParams
        The drum with ``beta`` at its first grid value (``alpha`` is fixed).
    betas : numpy.ndarray, shape (G,)
        Angles of sensor B, rad.
    rule_violated : numpy.ndarray of bool, shape (G,)
        ``beta = alpha + m pi`` (the case the Observability Rule forbids).
    rank_c : numpy.ndarray of int, shape (G,)
        Rank of C.
    controllable, state_observable, input_observable : numpy.ndarray of bool, shape (G,)
        Kalman controllability, Kalman observability, and left invertibility of ``G(s)``.
    sensor_a_alone_observable : bool
        Kalman observability with sensor A only (C of one row).
    """

    name: str
    description: str
    params: DrumParams
    betas: np.ndarray
    rule_violated: np.ndarray
    rank_c: np.ndarray
    controllable: np.ndarray
    state_observable: np.ndarray
    input_observable: np.ndarray
    sensor_a_alone_observable: bool

    @property
    def state_follows_rule(self) -> bool:
        """State observability fails exactly where the rule is violated."""
        return bool(np.array_equal(self.state_observable, ~self.rule_violated))

    @property
    def input_follows_rule(self) -> bool:
        """Input observability fails exactly where the rule is violated."""
        return bool(np.array_equal(self.input_observable, ~self.rule_violated))

    @property
    def observable_but_not_input_observable(self) -> int:
        """Grid points that are controllable and state-observable yet not input-observable.

        Non-zero counts refute "controllable and observable, hence input-observable"
        (Sec. III-C) for this drum.
        """
        return int(np.sum(self.controllable & self.state_observable & ~self.input_observable))


@dataclass(frozen=True)
class ObservabilityRuleReport:
    """Result of :func:`observability_rule_analysis`: one :class:`RuleCase` per drum."""

    alpha: float
    cases: tuple[RuleCase, ...]

    def summary(self) -> str:
        """Plain-text report of what the numbers say."""
        lines = [
            f"Observability Rule beta != alpha + m*pi, alpha = {math.degrees(self.alpha):.1f} deg, "
            f"beta swept over {self.cases[0].betas.size} angles in [alpha - 180, alpha + 180] deg"
        ]
        for case in self.cases:
            p = case.params
            wn, zeta = p.natural_frequencies, p.damping_ratios
            bad = np.degrees(case.betas[case.rule_violated] - self.alpha)
            fail_state = np.degrees(case.betas[~case.state_observable] - self.alpha)
            fail_input = np.degrees(case.betas[~case.input_observable] - self.alpha)
            lines += [
                "",
                f"[{case.name}: {case.description}] Ixx={p.inertia_xx:.4g} Iyy={p.inertia_yy:.4g} kg m^2, "
                f"wn=({wn[0]:.2f}, {wn[1]:.2f}) rad/s, zeta=({zeta[0]:.4f}, {zeta[1]:.4f})",
                f"  rule violated at beta - alpha = {_degrees_list(bad)}",
                f"  controllable everywhere: {bool(case.controllable.all())}",
                f"  state observability (Kalman rank) fails at beta - alpha = {_degrees_list(fail_state)}"
                f"  -> follows the rule: {case.state_follows_rule}",
                f"  input observability (left invertibility) fails at beta - alpha = "
                f"{_degrees_list(fail_input)}  -> follows the rule: {case.input_follows_rule}",
                f"  rank C where the rule is violated: {sorted(set(case.rank_c[case.rule_violated].tolist()))}",
                f"  sensor A alone gives state observability: {case.sensor_a_alone_observable}",
                f"  controllable + observable but NOT input-observable at "
                f"{case.observable_but_not_input_observable} grid angles",
            ]
        lines += ["", "Finding: " + self.finding()]
        return "\n".join(lines)

    def finding(self) -> str:
        """One-paragraph conclusion drawn from the cases (not a fixed string)."""
        parts = []
        for case in self.cases:
            if case.input_follows_rule and case.state_follows_rule:
                parts.append(f"for the {case.name} drum both state and input observability follow the rule")
            elif case.input_follows_rule:
                parts.append(
                    f"for the {case.name} drum only input observability (left invertibility, "
                    f"rank C = 2) follows the rule; the system stays state-observable at "
                    f"beta = alpha + m*pi{' (one sensor suffices)' if case.sensor_a_alone_observable else ''}"
                )
            elif case.state_follows_rule:
                parts.append(f"for the {case.name} drum only state observability follows the rule")
            else:
                parts.append(f"for the {case.name} drum neither criterion follows the rule")
        return "; ".join(parts) + "."


def _degrees_list(values: np.ndarray) -> str:
    return "none" if values.size == 0 else "[" + ", ".join(f"{v:.1f}" for v in values) + "]"


def symmetric_drum(params: DrumParams) -> DrumParams:
    """A fully symmetric copy of ``params``: ``I_xx = I_yy`` (their mean), equal damping.

    The bearing terms are dropped and every spring gets the mean dashpot strength, so both
    axes have the same ``wn`` and ``zeta`` when the layout has ``K_ss = K_cc``.
    """
    inertia = 0.5 * (params.inertia_xx + params.inertia_yy)
    damping = float(np.mean(params.spring_damping))
    return params.replace(
        inertia_xx=inertia,
        inertia_yy=inertia,
        bearing_damping_theta=0.0,
        bearing_damping_psi=0.0,
        spring_damping=(damping,) * params.n_springs,
        require_observable=False,
    )


def observability_rule_analysis(
    params: DrumParams | None = None, alpha: float = math.pi / 4, n_beta: int = 360
) -> ObservabilityRuleReport:
    """Which criterion does the Observability Rule ``beta != alpha + m pi`` (Sec. III-C) follow?

    Sweeps the angle ``beta`` of sensor B over ``[alpha - pi, alpha + pi]`` (a grid that
    contains ``alpha - pi``, ``alpha`` and ``alpha + pi`` exactly) with sensor A fixed at
    ``alpha`` and evaluates, at every ``beta``,

    - controllability, ``rank [B, AB, A^2 B, A^3 B] = 4``;
    - state observability, ``rank [C; CA; CA^2; CA^3] = 4`` (Kalman);
    - input observability, left invertibility of ``G(s) = C (sI - A)^{-1} B``, i.e. normal
      rank 2, the condition for reconstructing the leak torque ``d`` from ``y``.

    Two drums are analysed: ``params`` as given (default the Table I calibration, whose axes
    have distinct modes because ``I_xx != I_yy``) and :func:`symmetric_drum` of it
    (``I_xx = I_yy``, equal damping, so both axes share one repeated mode).

    What the algebra predicts, and what the sweep checks: ``beta = alpha + m pi`` makes the
    rows of C parallel, so ``rank C = 1`` and ``rank G(s) <= 1``: input observability
    fails for any drum. State observability needs, by the PBH test, C to see each mode; with
    distinct modes one sensor at an angle that is not a multiple of ``pi/2`` already does,
    so it does not fail there. With a repeated mode the 2-D eigenspace needs ``rank C = 2``,
    and state observability fails exactly where the rule says.

    Parameters
    ----------
    params : DrumParams, optional
        Default ``DrumParams.paper()``.
    alpha : float
        Angle of sensor A, rad.
    n_beta : int
        Number of grid steps over the full turn (even).

    Returns
    -------
    ObservabilityRuleReport
    """
    if n_beta < 4 or n_beta % 2:
        raise ValueError(f"n_beta must be an even integer >= 4, got {n_beta!r}")
    base = DrumParams.paper() if params is None else params
    steps = np.arange(-(n_beta // 2), n_beta // 2 + 1)
    betas = alpha + steps * (2.0 * math.pi / n_beta)
    # Exactly on the grid where steps is a multiple of n_beta / 2 (beta - alpha = m pi).
    violated = steps % (n_beta // 2) == 0
    cases = []
    drums = (
        ("calibrated", "as given (Table I by default), Ixx != Iyy", base.replace(require_observable=False)),
        ("symmetric", "Ixx = Iyy, equal damping", symmetric_drum(base)),
    )
    for name, description, drum in drums:
        a_mat, b_mat, _ = linear_model(drum)
        gain = drum.sensor_stiffness * drum.sensor_radius
        ctrl, state, inp, rank = [], [], [], []
        for beta in betas:
            c_mat = output_rows(gain, (alpha, beta))
            ctrl.append(is_controllable(a_mat, b_mat))
            state.append(is_observable(a_mat, c_mat))
            inp.append(is_input_observable(a_mat, b_mat, c_mat))
            rank.append(int(np.linalg.matrix_rank(c_mat / gain, tol=1e-9)))
        cases.append(
            RuleCase(
                name=name,
                description=description,
                params=drum.replace(sensor_angles_rad=(alpha, float(betas[0]))),
                betas=betas,
                rule_violated=violated,
                rank_c=np.asarray(rank),
                controllable=np.asarray(ctrl),
                state_observable=np.asarray(state),
                input_observable=np.asarray(inp),
                sensor_a_alone_observable=is_observable(a_mat, output_rows(gain, (alpha,))),
            )
        )
    return ObservabilityRuleReport(alpha=float(alpha), cases=tuple(cases))
