import pytest

from highalpha_env.aircraft import Aircraft


@pytest.fixture(scope="session")
def ac():
    return Aircraft.load("delta65")
