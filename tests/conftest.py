import pytest

from counterfault.plants import dc_motor


@pytest.fixture(scope="session")
def plant():
    return dc_motor()


@pytest.fixture(scope="session")
def nominal(plant):
    return plant.defaults()
