"""The compiled WGS-84 conversions agree with pymap3d, the reference implementation."""

import numpy as np
import pymap3d
import pytest

from flightstack.geodetic import DEFAULT_HOME, Home, geodetic_to_ned, ned_to_geodetic


@pytest.mark.parametrize(
    "home", [DEFAULT_HOME, Home(-33.9, 151.2, 40.0), Home(78.2, 15.6, 0.0), Home(0.0, -179.9, 5.0)]
)
def test_agrees_with_pymap3d_to_micrometres(home: Home) -> None:
    rng = np.random.default_rng(7)
    for pos in rng.normal(0.0, [2000.0, 2000.0, 300.0], size=(200, 3)):
        ours = ned_to_geodetic(pos, home)
        ref = pymap3d.ned2geodetic(*pos, home.lat_deg, home.lon_deg, home.alt_m)
        assert ours[0] == pytest.approx(float(ref[0]), abs=1e-10)
        assert ours[1] == pytest.approx(float(ref[1]), abs=1e-10)
        assert ours[2] == pytest.approx(float(ref[2]), abs=1e-5)
        back = geodetic_to_ned(*ours, home)
        assert np.allclose(back, pos, atol=1e-6)
        ref_back = pymap3d.geodetic2ned(*ours, home.lat_deg, home.lon_deg, home.alt_m)
        assert np.allclose(back, np.array(ref_back, dtype=float), atol=1e-6)
