"""Shared fixtures: the shipped parameter sets and random states."""

import numpy as np
import pytest

import rvm1

SETS = ("cad", "solid")


@pytest.fixture(scope="session", params=SETS)
def robot(request):
    """Each shipped parameter set in turn."""
    return rvm1.load(request.param)


@pytest.fixture
def rng():
    return np.random.default_rng(20161216)
