"""Test configuration: strict promotion everywhere, float64 on request."""

import jax
import numpy as np
import pytest

# Silent broadcasting and silent dtype promotion become errors (as equinox's tests do).
jax.config.update("jax_numpy_rank_promotion", "raise")
jax.config.update("jax_numpy_dtype_promotion", "strict")


@pytest.fixture
def x64():
    """Run the test in float64 (reference comparisons at tight tolerances)."""
    with jax.enable_x64(True):
        yield


@pytest.fixture
def rng():
    return np.random.default_rng(0)


def pytest_collection_modifyitems(config, items):
    for item in items:
        if "x64" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.x64)


def pytest_configure(config):
    config.addinivalue_line("markers", "x64: runs in float64 (uses the x64 fixture)")
