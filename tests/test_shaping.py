"""Input shapers against their closed forms, an integrated oscillator and the published
insensitivity bands (docs/validation.md §V24)."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from flexarm_ocp.core.errors import ModelInputError
from flexarm_ocp.shaping import residual_vibration, shaper

W = 2 * math.pi * 2.5   # a 2.5 Hz mode


@pytest.mark.parametrize("kind, power", [("zv", 1), ("zvd", 2), ("zvdd", 3)])
def test_undamped_zv_family_is_a_power_of_cos(kind, power):
    # undamped ZV-D^n: V(r) = |cos(π r / 2)|^(n+1) (Singer & Seering 1990)
    s = shaper(kind, W)
    r = np.linspace(0.1, 2.5, 200)
    assert np.allclose(s.residual_vibration(r * W), np.abs(np.cos(np.pi * r / 2)) ** power,
                       atol=1e-12)
    assert s.amplitudes.sum() == pytest.approx(1.0)
    assert s.duration == pytest.approx(power * math.pi / W)


@pytest.mark.parametrize("kind, width", [
    ("zv", 4 / math.pi * math.asin(0.05)),                 # 0.0637: ±3 %
    ("zvd", 4 / math.pi * math.asin(math.sqrt(0.05))),     # 0.2871: ±14 %
    ("zvdd", 4 / math.pi * math.asin(0.05 ** (1 / 3))),    # 0.4804
    ("ei", 2 * (1 - math.acos((0.05 - 0.475) / 0.525) / math.pi)),   # 0.3995: ±20 %
])
def test_five_percent_insensitivity_bands(kind, width):
    s = shaper(kind, W)
    assert s.insensitivity(0.05) == pytest.approx(width, abs=1e-6)
    # the published figures: ZV 0.06, ZVD 0.29, EI 0.40 (Singhose, Seering & Singer 1994)
    published = {"zv": 0.06, "zvd": 0.29, "ei": 0.40}
    if kind in published:
        assert abs(s.insensitivity(0.05) - published[kind]) < 0.01


def test_undamped_ei_closed_form():
    v = 0.05
    s = shaper("ei", W, vtol=v)
    T = 2 * math.pi / W
    assert np.allclose(s.amplitudes, [(1 + v) / 4, (1 - v) / 2, (1 + v) / 4])
    assert np.allclose(s.times, [0, T / 2, T])
    assert s.residual_vibration(W) == pytest.approx(v)


@pytest.mark.parametrize("zeta", [0.02, 0.05, 0.1, 0.2])
def test_damped_shapers_meet_their_conditions(zeta):
    for kind in ("zv", "zvd", "zvdd"):
        s = shaper(kind, W, zeta)
        assert s.residual_vibration(W) < 1e-12
        if kind != "zv":   # zero derivative at the design frequency
            h = 1e-5 * W
            assert abs(s.residual_vibration(W + h) - s.residual_vibration(W - h)) / (2 * h) \
                * W < 1e-8
    s = shaper("ei", W, zeta)
    assert s.residual_vibration(W) == pytest.approx(0.05, abs=1e-10)
    r = np.linspace(0.5, 1.5, 20001)
    V = s.residual_vibration(r * W)
    assert np.argmax(V[(r > 0.9) & (r < 1.1)]) == pytest.approx(2000, abs=2)   # max at r = 1
    assert V[r < 1].min() < 1e-4 and V[r > 1].min() < 1e-4                   # two zeros


@pytest.mark.parametrize("zeta", [0.05, 0.1])
def test_damped_ei_amplitudes_match_the_published_curve_fit(zeta):
    # Singhose, Seering & Singer (ASME J. Mech. Design 116, 1994): curve fits of the damped
    # EI amplitudes for 0 <= ζ <= 0.3, quoted to about 1e-3
    v = 0.05
    A1 = 0.24968 + 0.24961 * v + 0.80008 * zeta + 1.23328 * v * zeta + 0.49599 * zeta ** 2 \
        + 3.17316 * v * zeta ** 2
    A3 = 0.25149 + 0.21474 * v - 0.83249 * zeta + 1.41498 * v * zeta + 0.85181 * zeta ** 2 \
        - 4.90094 * v * zeta ** 2
    s = shaper("ei", W, zeta, vtol=v)
    assert s.amplitudes[0] == pytest.approx(A1, abs=1e-3)
    assert s.amplitudes[2] == pytest.approx(A3, abs=1e-3)


@pytest.mark.parametrize("kind", ["zv", "zvd", "ei"])
def test_residual_vibration_matches_an_integrated_oscillator(kind):
    # impulses as velocity kicks on x'' + 2ζω x' + ω² x = 0; amplitude after the last one,
    # relative to that of a single unit impulse given at that instant (Singer & Seering's
    # normalisation)
    zeta, w = 0.08, W * 1.13   # off the design frequency, with damping
    s = shaper(kind, W, 0.05)

    def amplitude(A, t):
        x = np.zeros(2)
        for i, (Ai, ti) in enumerate(zip(A, t)):
            x[1] += Ai
            t_next = t[i + 1] if i + 1 < len(t) else t[-1]
            if t_next > ti:
                x = solve_ivp(lambda _, y: [y[1], -2 * zeta * w * y[1] - w * w * y[0]],
                              (ti, t_next), x, rtol=1e-12, atol=1e-14).y[:, -1]
        wd = w * math.sqrt(1 - zeta ** 2)
        # amplitude of the free decaying oscillation at that instant
        return math.hypot(x[0], (x[1] + zeta * w * x[0]) / wd)

    single = amplitude([1.0], [0.0])
    assert amplitude(s.amplitudes, s.times) / single == pytest.approx(
        residual_vibration(s.amplitudes, s.times, w, zeta), rel=1e-8)


def test_multimode_shaper_cancels_both_modes():
    s = shaper("zvd", [W, 3.7 * W], [0.01, 0.03])
    assert s.kind == "zvd*zvd" and s.amplitudes.sum() == pytest.approx(1.0)
    assert s.residual_vibration(W, 0.01) < 1e-12
    assert s.residual_vibration(3.7 * W, 0.03) < 1e-12
    assert s.duration == pytest.approx(shaper("zvd", W, 0.01).duration
                                       + shaper("zvd", 3.7 * W, 0.03).duration)


def test_apply_shapes_a_step_into_a_staircase():
    s = shaper("zvd", W)
    t = np.linspace(-1, 1, 2001)
    step = (t >= 0).astype(float)
    t_out, u = s.apply(t, step)
    assert t_out[-1] == pytest.approx(1 + s.duration, abs=1e-3)
    for ti, level in zip(s.times, np.cumsum(s.amplitudes)):
        assert np.interp(ti + 1e-3, t_out, u) == pytest.approx(level, abs=1e-9)
    two = s.apply(t, np.column_stack([step, 2 * step]))[1]
    assert two.shape == (t_out.size, 2) and np.allclose(two[:, 1], 2 * u)


@pytest.mark.parametrize("args, says", [
    (("zx", W), "kind"), (("zv", -1.0), "frequency"), (("zv", float("nan")), "frequency"),
    (("zv", W, -0.1), "damping"), (("zv", W, 1.0), "damping"), (("ei", W, 0.35), "damping"),
    (("zv", []), "frequency"),
])
def test_bad_shaper_requests_are_refused(args, says):
    with pytest.raises(ModelInputError, match=says):
        shaper(*args)
    with pytest.raises(ModelInputError, match="vtol"):
        shaper("ei", W, vtol=1.5)
