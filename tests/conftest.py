import numpy as np
import pytest

from clfluid.cl import get_runtime

# Awkward sizes (nx, ny, nz): not multiples of any work-group size, odd and even mixed.
AWKWARD = [(13, 11, 7), (33, 17, 65)]


@pytest.fixture(scope="session")
def rt():
    return get_runtime()


@pytest.fixture
def rng():
    return np.random.default_rng(20141214)
