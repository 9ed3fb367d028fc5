"""``Grid(elements="auto")``: element counts chosen so the in-band clamped frequencies are
converged, checked against the Euler–Bernoulli closed form (docs/validation.md §V44)."""
import warnings

import numpy as np
import pytest

import flexarm_ocp as fa
from flexarm_ocp.planning.elements import (
    BANDWIDTH_CYCLES,
    FREQUENCY_TOLERANCE,
    converged_elements,
)

# clamped-free Euler–Bernoulli beam: β_k L (roots of cos βL cosh βL = −1)
BETA_L = np.array([1.875104068711961, 4.694091132974175, 7.854757438237613,
                   10.99554073487547])


def _analytic(link):
    return BETA_L**2 * np.sqrt(link.EI / (link.mass_per_length * link.length**4))


@pytest.mark.parametrize("T, expected", [(1.0, 2), (0.38, 8)])
def test_counts_converge_the_in_band_modes_to_the_closed_form(T, expected):
    arm = fa.load_arm("paper", elements=1)     # no payload, no hub mass: a plain cantilever
    counts, worst = converged_elements(arm, T, T / 100)
    assert counts == [expected]
    assert worst[0] <= FREQUENCY_TOLERANCE
    from flexarm_ocp.model.fem import link_matrices
    from flexarm_ocp.model.reduction import clamped_link_modes, outboard_load
    link = arm.links[0]
    omega, _ = clamped_link_modes(link_matrices(link.length, link.mass_per_length, link.EI,
                                                counts[0]), outboard_load(arm, 0))
    exact = _analytic(link)
    band = 2 * np.pi * BANDWIDTH_CYCLES / T
    k = max(1, int(np.sum(exact <= band)))
    # cubic Hermite frequencies converge as h⁴: the error is 16/15 of the last change
    np.testing.assert_array_less(np.abs(omega[:k] - exact[:k]) / exact[:k],
                                 1.1 * FREQUENCY_TOLERANCE)


def test_none_keeps_the_models_counts_and_auto_reports_the_choice():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = fa.FlexibleArmModel(fa.load_arm("paper", elements=1))
        kept = fa.plan(m, np.pi / 2, duration=1.0, verify=False,
                       grid=fa.Grid(intervals=50, elements=None))
        auto = fa.plan(m, np.pi / 2, duration=1.0, verify=False, grid=fa.Grid(intervals=50))
    assert kept.model is m and kept.summary()["elements"] == [1]
    assert auto.model.arm.n_elements == (2,) and auto.summary()["elements"] == [2]
    assert "elements [1] → [2] per link" in auto.message
    with pytest.raises(fa.PlanInputError, match="elements"):
        fa.plan(m, np.pi / 2, duration=1.0, grid=fa.Grid(elements=8))
