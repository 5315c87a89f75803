"""Shared fixtures: the paper's arm (true and estimated) and seeded random states."""

from __future__ import annotations

import numpy as np
import pytest

from taskspace_fsmc.robots import load_robot


@pytest.fixture(scope="session")
def two_link():
    return load_robot("two_link")


@pytest.fixture()
def plant(two_link):
    return two_link.task_model()


@pytest.fixture()
def estimate():
    return load_robot("two_link", estimated=True).task_model()


@pytest.fixture()
def rng():
    return np.random.default_rng(20261214)


def random_two_link_states(rng, n, min_abs_sin_q2=0.2):
    """n seeded (q, qd) pairs with |sin q2| >= min_abs_sin_q2 (away from the singularity)."""
    out = []
    while len(out) < n:
        q = rng.uniform(-np.pi, np.pi, 2)
        if abs(np.sin(q[1])) >= min_abs_sin_q2:
            out.append((q, rng.normal(scale=2.0, size=2)))
    return out
