"""The membership functions and the TSK switching function."""

from __future__ import annotations

import numpy as np
import pytest

from taskspace_fsmc.fuzzy import rule_strengths, smf, switching_function, tsk_output, zmf


@pytest.mark.parametrize("gamma", [0.05, 0.2783, 0.5, 2.0])
def test_memberships_are_continuous_splines(gamma):
    s = np.linspace(-3 * gamma, 3 * gamma, 60001)
    for f in (zmf(s, -gamma, gamma), smf(s, -gamma, gamma)):
        assert f.min() >= 0 and f.max() <= 1
        # continuity: the largest jump between neighbours is what the slope 2/gamma allows
        assert np.max(np.abs(np.diff(f))) <= 2 / gamma * (s[1] - s[0]) * 1.0001
    assert zmf(-gamma, -gamma, gamma) == 1 and zmf(gamma, -gamma, gamma) == 0
    assert zmf(0.0, -gamma, gamma) == pytest.approx(0.5)


def test_printed_formula_agrees_at_gamma_half():
    """paper/notes.md: eq (37) as printed equals zmf at gamma = 0.5."""
    s = np.linspace(-0.5, 0.5, 101)
    printed = np.where(s <= 0, 1 - 2 * (s + 0.5) ** 2, 2 * (s - 0.5) ** 2)
    assert np.allclose(zmf(s, -0.5, 0.5), printed, atol=1e-15)


@pytest.mark.parametrize("g1,g2", [(0.5, 0.5), (0.2783, 0.2621), (0.1, 1.0)])
def test_switching_function_bounded_saturating_continuous(g1, g2):
    s = np.linspace(-3, 3, 120001)
    phi = switching_function(s, g1, g2)
    assert np.all(np.abs(phi) <= 1)
    assert np.all(phi[s <= -max(g1, g2)] == -1) and np.all(phi[s >= max(g1, g2)] == 1)
    assert np.max(np.abs(np.diff(phi))) < 1e-3
    mu1, mu2 = rule_strengths(s, g1, g2)
    assert np.all(mu1 + mu2 > 0)


def test_switching_function_is_odd_for_equal_widths():
    s = np.linspace(-1, 1, 2001)
    phi = switching_function(s, 0.3, 0.3)
    assert np.allclose(phi, -phi[::-1], atol=1e-15)
    assert np.allclose(phi, 2 * smf(s, -0.3, 0.3) - 1, atol=1e-15)


def test_tsk_output_equals_smc_with_phi(rng):
    s = rng.normal(size=200)
    F_hat, K, As = rng.normal(size=200) * 50, 80.0, rng.normal(size=200) * 10
    F_p, F_n = F_hat + K - As, F_hat - K - As
    y = tsk_output(s, F_p, F_n, 0.2783, 0.2621)
    assert np.allclose(y, F_hat - As - K * switching_function(s, 0.2783, 0.2621), atol=1e-10)
