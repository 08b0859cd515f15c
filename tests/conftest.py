import copy
import tomllib

import pytest

from flightstack.airframe import AIRFRAME_DIR, load_airframe


@pytest.fixture(scope="session")
def iris():
    return load_airframe("iris")


@pytest.fixture
def iris_table():
    """The Iris airframe file as a TOML table, for building variants."""
    return copy.deepcopy(tomllib.loads((AIRFRAME_DIR / "iris.toml").read_text()))
