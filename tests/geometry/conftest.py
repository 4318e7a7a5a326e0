import pytest

from e2eplan.geometry import World
from e2eplan.geometry.testing import random_world


@pytest.fixture(scope="session")
def big_world() -> World:
    """200 obstacles on 50 x 50 x 6 m (the benchmark's world)."""
    return random_world(0, 100, 100)


@pytest.fixture(scope="session")
def small_world() -> World:
    """A dense 10 x 10 x 4 m world with overlapping obstacles."""
    return random_world(3, 12, 12, size=(10.0, 10.0, 4.0))

