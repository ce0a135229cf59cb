"""Reproductions of the paper: Table I, Fig. 5, the observability analysis and the CLI."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

from leakgym import paper
from leakgym.physics.drum_params import PAPER_WN_THETA, DrumParams
from leakgym.physics.observability import observability_rule_analysis


@pytest.fixture(scope="module")
def table1():
    return paper.reproduce_table1()


@pytest.fixture(scope="module")
def fig5():
    return paper.reproduce_fig5()


def test_table1_recovered_within_half_a_percent(table1):
    errors = table1.relative_errors()
    assert set(errors) == {"wn1", "zeta1", "wn2", "zeta2"}
    for name, err in errors.items():
        assert abs(err) < 5e-3, (name, err)
    # The fits describe the traces: the response really is second order per axis.
    assert table1.fit_x.rms_residual < 1e-2 and table1.fit_y.rms_residual < 1e-2
    # The gains of Eq. 28 agree with the linear model's (in N/N, not Table I's sensor units).
    assert table1.gains[0] == pytest.approx(table1.expected["K1"], rel=5e-3)
    assert table1.gains[1] == pytest.approx(table1.expected["K2"], rel=5e-3)


def test_second_order_fit_recovers_a_known_response():
    t = np.linspace(0.0, 0.5, 4001)
    wn, zeta = 90.0, 0.05
    y = -0.7 * np.exp(-zeta * wn * t) * np.sin(wn * math.sqrt(1 - zeta**2) * t)
    fit = paper.second_order_fit(t, y)
    assert fit.wn == pytest.approx(wn, rel=1e-8)
    assert fit.zeta == pytest.approx(zeta, rel=1e-8)
    assert fit.amplitude == pytest.approx(-0.7, rel=1e-8)
    assert abs(fit.phase) < 1e-8
    with pytest.raises(ValueError, match="zero crossings"):
        paper.second_order_fit(t, np.exp(-t))


def test_fig5_eight_distinct_response_pairs(fig5):
    assert fig5.nonlinear.shape == (8, fig5.t.size, 2)
    np.testing.assert_allclose(fig5.phi, np.arange(8) * math.pi / 4)
    assert fig5.min_pair_distance() > 0.3
    # Opposite angles give opposite torques (Eq. 7) and, the model being odd, negated traces.
    np.testing.assert_allclose(fig5.nonlinear[4:], -fig5.nonlinear[:4], atol=1e-9)


def test_fig5_sign_and_size_pattern_equals_linear_prediction(fig5):
    signs_nl, sizes_nl = fig5.pattern(fig5.nonlinear)
    signs_lin, sizes_lin = fig5.pattern(fig5.linear)
    np.testing.assert_array_equal(signs_nl, signs_lin)
    assert np.all(signs_nl != 0)
    np.testing.assert_allclose(sizes_nl, sizes_lin, atol=1e-3)
    # Where Eq. 27 gives a clear sensitivity, the peak has its sign.
    eq27 = fig5.sensitivity
    clear = np.abs(eq27) > 0.5 * np.abs(eq27).max()
    assert clear.sum() == 12  # 8 panels x 2 sensors, less the four with cos(a - phi) = 0
    np.testing.assert_array_equal(signs_nl[clear], np.sign(eq27[clear]))
    # The sensor at the leak angle (or opposite it) sees the largest swing (Optimality Rule).
    best = np.abs(eq27) > 0.99 * np.abs(eq27).max()
    assert np.all(sizes_nl[best] > sizes_nl[~best].max())


def test_design_angles_controllable_observable_input_observable():
    report = paper.observability_report()
    assert "controllable: True, observable: True, input-observable: True" in report
    assert "Optimality Rule (a* = phi + m*pi): holds = True" in report


def test_observability_rule_follows_input_observability():
    report = observability_rule_analysis(n_beta=72)
    calibrated, symmetric = report.cases
    assert calibrated.rule_violated.sum() == 3  # beta - alpha = -pi, 0, pi
    assert calibrated.controllable.all() and symmetric.controllable.all()
    # Ixx != Iyy: distinct modes, so the drum stays state-observable everywhere (even with
    # sensor A alone); only input observability fails where the rule is violated.
    assert calibrated.state_observable.all()
    assert calibrated.sensor_a_alone_observable
    assert calibrated.input_follows_rule and not calibrated.state_follows_rule
    assert calibrated.observable_but_not_input_observable == 3
    np.testing.assert_array_equal(calibrated.rank_c[calibrated.rule_violated], 1)
    # Fully symmetric drum: one repeated mode, and state observability fails there too.
    assert symmetric.params.inertia_xx == symmetric.params.inertia_yy
    assert symmetric.params.damping_ratios[0] == pytest.approx(symmetric.params.damping_ratios[1], rel=1e-12)
    assert symmetric.state_follows_rule and symmetric.input_follows_rule
    assert not symmetric.sensor_a_alone_observable
    assert "only input observability" in report.finding()


@pytest.mark.parametrize("phi", [math.pi / 8, 0.0])
def test_linear_and_nonlinear_agree_at_small_tilt_only(phi):
    small = paper.linear_nonlinear_error(tilt_deg=0.5, phi=phi)
    large = paper.linear_nonlinear_error(tilt_deg=35.0, phi=phi)
    assert small < 1e-3
    assert large > 1e-2
    assert large > 100 * small


def test_fig5_command_writes_png(tmp_path, capsys):
    out = tmp_path / "figs" / "fig5.png"
    assert paper.main(["fig5", "--out", str(out)]) == 0
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(data) > 20_000
    width, height = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    assert width > 800 and height > 300
    assert os.listdir(out.parent) == ["fig5.png"]  # no temporary file left behind
    assert "wrote" in capsys.readouterr().out


def test_table1_and_observability_commands_print(tmp_path, capsys):
    plot = tmp_path / "table1.png"
    assert paper.main(["table1", "--plot", str(plot)]) == 0
    text = capsys.readouterr().out
    for key in ("wn1", "zeta1", "wn2", "zeta2", "159.42", "146.63"):
        assert key in text
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert paper.main(["observability", "--n-beta", "36"]) == 0
    assert "Finding:" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        paper.main(["nonsense"])


def test_atomic_write_leaves_old_file_on_failure(tmp_path):
    target = tmp_path / "fig.png"
    target.write_bytes(b"old")

    class Broken:
        def savefig(self, handle, **kwargs):
            handle.write(b"partial")
            raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        paper.save_figure_atomic(Broken(), target)
    assert target.read_bytes() == b"old"
    assert os.listdir(tmp_path) == ["fig.png"]


def test_table1_for_other_parameters_follows_the_model():
    """The identification is not tuned to Table I: a different drum gives its own values."""
    drum = DrumParams.paper(inertia_xx=5.0e-5, bearing_damping_psi=1.0e-3)
    result = paper.reproduce_table1(drum)
    wn, zeta = drum.natural_frequencies, drum.damping_ratios
    got = result.recovered
    assert got["wn1"] == pytest.approx(wn[0], rel=5e-3) and got["zeta1"] == pytest.approx(zeta[0], rel=5e-3)
    assert got["wn2"] == pytest.approx(wn[1], rel=5e-3) and got["zeta2"] == pytest.approx(zeta[1], rel=5e-3)
    assert abs(got["wn1"] / PAPER_WN_THETA - 1) > 0.05
