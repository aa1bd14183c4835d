"""Gains of eqs. (7)-(11): the roots, the bounds, positivity, the small-error limit."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from varigain.control.gains import (
    SHAPES,
    ConstantGains,
    SaturatingGains,
    constant_gains,
    eq11_bound,
    feedback_bound,
    kmax_from_eq11,
    saturating_gains,
    shape_integral,
    shape_ratio,
)
from varigain.errors import ConfigError


def test_eq11_roots_by_hand():
    # a_max - xdd_0 = 10: k + 2 sqrt(k) = 10 -> sqrt(k) = -1 + sqrt(11), k = 12 - 2 sqrt(11)
    k = kmax_from_eq11([10.0, 1.5, 3.0], [0.0, 0.25, 0.0])
    assert k[0] == pytest.approx(12.0 - 2.0 * np.sqrt(11.0), rel=1e-14)
    # a_max - xdd_0 = 1.25: sqrt(k) = -1 + 1.5, k = 0.25
    assert k[1] == pytest.approx(0.25, rel=1e-14)
    # a_max - xdd_0 = 3: sqrt(k) = 1, k = 1
    assert k[2] == pytest.approx(1.0, rel=1e-14)
    assert np.allclose(k + 2 * np.sqrt(k), [10.0, 1.25, 3.0], rtol=1e-14)


def test_eq11_without_positive_root_names_the_axis_and_both_numbers():
    with pytest.raises(
        ConfigError,
        match=r"eq\. \(11\) has no positive root on axis y: a_max = 0\.2 m/s\^2 must exceed "
        r"xdd_0 = 0\.228937 m/s\^2, the bound on the reference acceleration",
    ):
        kmax_from_eq11([1.5, 0.2, 10.0], [0.228937, 0.228937, 0.0])


def test_at_zero_error_the_saturating_gains_are_the_constant_pd():
    for shape in SHAPES:
        g = saturating_gains([180.0] * 3, [0.25, 5.2, 5.4], shape)
        kp, kv = g.at(np.zeros(3), np.zeros(3))
        ckp, ckv = constant_gains([180.0] * 3).at(np.zeros(3), np.zeros(3))
        assert np.array_equal(kp, ckp)
        assert np.allclose(kv, ckv, rtol=1e-15)
        assert np.allclose(kv, 2 * np.sqrt(180.0), rtol=1e-15)


@pytest.mark.parametrize("shape", SHAPES)
@settings(max_examples=300, deadline=None)
@given(
    e=st.floats(-1e3, 1e3, allow_nan=False),
    ed=st.floats(-1e3, 1e3, allow_nan=False),
    kp=st.floats(1e-2, 1e4),
    kmax=st.floats(1e-3, 1e3),
)
def test_gains_are_positive_and_the_p_action_is_bounded(shape, e, ed, kp, kmax):
    g = saturating_gains([kp], [kmax], shape)
    Kp, Kv = g.at([e], [ed])
    assert Kp[0] > 0 or abs(e) > 1e2  # tanh(u)/u underflows to 0 only for huge u
    assert Kv[0] > 0 or abs(ed) > 1e2 or Kp[0] == 0
    assert Kp[0] <= kp * (1 + 1e-12)
    assert abs(Kp[0] * e) <= kmax * (1 + 1e-12)
    # the default v_0 = sqrt(k_max / k_p) bounds the damping term by 2 sqrt(k_max)
    assert abs(Kv[0] * ed) <= 2 * np.sqrt(kmax) * (1 + 1e-12)


@pytest.mark.parametrize("shape", SHAPES)
@settings(max_examples=500, deadline=None)
@given(
    e=st.floats(-1e3, 1e3, allow_nan=False),
    ed=st.floats(-1e3, 1e3, allow_nan=False),
    kp=st.floats(1e-2, 1e4),
    a_max=st.floats(0.1, 1e3),
    xdd0_fraction=st.floats(0.0, 0.99),
)
def test_eq11_bounds_the_commanded_acceleration_for_every_state(shape, e, ed, kp, a_max,
                                                                xdd0_fraction):  # fmt: skip
    """|a - xdd_o| = |K_p e + K_v ed| <= k_max + 2 sqrt(k_max) = a_max - xdd_0 (eq. 11)."""
    xdd0 = xdd0_fraction * a_max
    kmax = kmax_from_eq11([a_max], [xdd0])
    g = saturating_gains([kp], kmax, shape)
    Kp, Kv = g.at([e], [ed])
    feedback = abs(Kp[0] * e + Kv[0] * ed)
    assert feedback <= (a_max - xdd0) * (1 + 1e-9) + 1e-12
    assert np.allclose(feedback_bound(g), a_max - xdd0, rtol=1e-9)


def test_an_explicit_v0_is_bounded_by_its_own_formula_and_may_break_eq11():
    g = saturating_gains([180.0], [0.25], "tanh", 1.0)
    _, Kv = g.at([0.0], [50.0])
    assert abs(Kv[0] * 50.0) <= feedback_bound(g)[0]
    assert feedback_bound(g)[0] == pytest.approx(0.25 + 2 * np.sqrt(180.0))  # 27.1 m/s^2
    assert eq11_bound(g)[0] == pytest.approx(0.25 + 2 * np.sqrt(0.25))  # what eq. (11) assumed
    assert feedback_bound(constant_gains([20.0])) is None


@pytest.mark.parametrize("shape", SHAPES)
def test_shapes_satisfy_remark_1(shape):
    code = SHAPES[shape]
    u = np.linspace(-5, 5, 4001)
    sigma = np.array([shape_ratio(code, x) * x for x in u])
    assert np.allclose(sigma, -sigma[::-1], atol=1e-15)  # odd
    assert np.all(np.diff(sigma) > 0)  # increasing (where float resolves it)
    wide = np.array([shape_ratio(code, x) * x for x in np.linspace(-1e3, 1e3, 2001)])
    assert np.all(np.abs(wide) <= 1) and np.all(np.abs(sigma) < 1)  # bounded by 1
    assert shape_ratio(code, 0.0) == 1.0  # unit slope at 0
    assert shape_ratio(code, 1e-5) == pytest.approx(1.0, abs=1e-9)
    # the antiderivative used by the Lyapunov function: S' = sigma, S(0) = 0
    h = 1e-6
    for x in (-3.0, -0.2, 0.5, 4.0):
        dS = (shape_integral(code, x + h) - shape_integral(code, x - h)) / (2 * h)
        assert dS == pytest.approx(shape_ratio(code, x) * x, abs=1e-8)
    assert shape_integral(code, 0.0) == pytest.approx(0.0, abs=1e-15)


def test_potential_is_the_integral_of_e_kp_e():
    g = saturating_gains([180.0], [0.25])
    e = 0.02
    mu = np.linspace(0.0, e, 20001)
    integrand = [m * g.at([m], [0.0])[0][0] for m in mu]
    assert g.potential([e]) == pytest.approx(np.trapezoid(integrand, mu), rel=1e-7)
    c = constant_gains([20.0])
    assert c.potential([0.3]) == pytest.approx(0.5 * 20.0 * 0.09)


def test_gain_validation_messages():
    with pytest.raises(
        ConfigError, match=r"kp must be finite and > 0 on every axis; got \[20.0, -1.0\]"
    ):
        constant_gains([20.0, -1.0])
    with pytest.raises(ConfigError, match="unknown gain shape 'sigmoid'; expected one of: tanh"):
        saturating_gains([1.0], [1.0], "sigmoid")


def test_each_kind_names_its_own_parameters_and_the_kernels_rows_follow():
    """Two classes, not one array whose rows mean different things per kind (issue 29)."""
    c = constant_gains([4.0, 9.0], [1.0, 2.0])
    s = saturating_gains([4.0, 9.0], [0.5, 2.0])
    assert isinstance(c, ConstantGains) and isinstance(s, SaturatingGains)
    assert np.array_equal(c.params, [[4.0, 9.0], [1.0, 2.0], [0.0, 0.0]])
    assert np.array_equal(s.params, np.vstack([s.kp, s.kmax, s.velocity_scale]))
    assert np.allclose(s.velocity_scale, np.sqrt([0.5 / 4.0, 2.0 / 9.0]), rtol=1e-15)
    assert not hasattr(c, "kmax") and not hasattr(s, "kv")
