import numpy as np
import pytest


@pytest.fixture
def np_rng():
    """A seeded generator, fresh for each test."""
    return np.random.default_rng(20250209)
