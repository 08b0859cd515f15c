import copy
import tomllib

import pytest
from hypothesis import settings

from flightstack.airframe import AIRFRAME_DIR, load_airframe

# Property tests explore the same examples on every run: the suite is deterministic.
settings.register_profile("deterministic", derandomize=True)
settings.load_profile("deterministic")


@pytest.fixture(scope="session")
def iris():
    return load_airframe("iris")


@pytest.fixture
def iris_table():
    """The Iris airframe file as a TOML table, for building variants."""
    return copy.deepcopy(tomllib.loads((AIRFRAME_DIR / "iris.toml").read_text()))
