import numpy as np
import pytest

from drrl_core import ik, references


@pytest.fixture(scope="session")
def lissajous_path_10s():
    """The evaluation reference, solved for 10 s plus look-ahead (shared by many tests)."""
    return ik.solve_path(references.lissajous(), 2600, 0.004)


@pytest.fixture
def rng():
    return np.random.default_rng(1234)
