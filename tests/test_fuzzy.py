"""The Table 4.1 fuzzy system: agreement with scikit-fuzzy and the properties the ASMC needs."""

import timeit

import numpy as np
import pytest

from flightstack.controllers.fuzzy import LABELS, RULES, SIGMA, UNIVERSE, FuzzySystem, centres

skfuzzy = pytest.importorskip("skfuzzy")
ctrl = pytest.importorskip("skfuzzy.control")

GRID_41 = np.linspace(-1.5, 1.5, 41)  # 0.075 apart: every third point of the 0.025 universe


@pytest.fixture(scope="module")
def fuzzy():
    return FuzzySystem()


def skfuzzy_system(fuzzy: FuzzySystem) -> "ctrl.ControlSystemSimulation":
    """Table 4.1 built independently with skfuzzy.control (Mamdani, min/max, centroid)."""
    universe = fuzzy.grid
    s = ctrl.Antecedent(universe, "s")
    sdot = ctrl.Antecedent(universe, "sdot")
    out = ctrl.Consequent(universe, "k", defuzzify_method="centroid")
    for var in (s, sdot, out):
        for label, c in zip(LABELS, centres(), strict=True):
            var[label] = skfuzzy.gaussmf(universe, c, SIGMA)
    rules = [
        ctrl.Rule(s[LABELS[i]] & sdot[LABELS[j]], out[RULES[i][j]])
        for i in range(7)
        for j in range(7)
    ]
    return ctrl.ControlSystemSimulation(ctrl.ControlSystem(rules))


def test_agrees_with_skfuzzy_control(fuzzy):
    """skfuzzy.control costs ~25 ms a point: an 11x11 grid of universe samples here, the
    41x41 grid against skfuzzy's membership/defuzz functions below."""
    sim = skfuzzy_system(fuzzy)
    grid = np.linspace(-1.5, 1.5, 11)  # 0.3 apart: on the 0.025 universe samples
    s, sd = np.meshgrid(grid, grid, indexing="ij")
    expected = np.empty(s.size)
    for n, (a, b) in enumerate(zip(s.ravel(), sd.ravel(), strict=True)):
        sim.input["s"], sim.input["sdot"] = a, b
        sim.compute()
        expected[n] = sim.output["k"]
    got = fuzzy.evaluate(s.ravel(), sd.ravel())
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)


def skfuzzy_functions(fuzzy: FuzzySystem, a: float, b: float) -> float:
    """Table 4.1 with skfuzzy's gaussmf and defuzz: memberships at the exact input."""
    c = centres()
    mu_s = np.array([skfuzzy.gaussmf(np.array([a]), ci, SIGMA)[0] for ci in c])
    mu_sd = np.array([skfuzzy.gaussmf(np.array([b]), ci, SIGMA)[0] for ci in c])
    out_mf = {
        label: skfuzzy.gaussmf(fuzzy.grid, ci, SIGMA) for label, ci in zip(LABELS, c, strict=True)
    }
    aggregated = np.zeros_like(fuzzy.grid)
    for i in range(7):
        for j in range(7):
            firing = min(mu_s[i], mu_sd[j])
            aggregated = np.fmax(aggregated, np.fmin(firing, out_mf[RULES[i][j]]))
    return skfuzzy.defuzz(fuzzy.grid, aggregated, "centroid")


def test_agrees_with_skfuzzy_functions_on_a_41x41_grid(fuzzy):
    s, sd = np.meshgrid(GRID_41, GRID_41, indexing="ij")
    expected = [skfuzzy_functions(fuzzy, a, b) for a, b in zip(s.ravel(), sd.ravel(), strict=True)]
    np.testing.assert_allclose(fuzzy.evaluate(s.ravel(), sd.ravel()), expected, rtol=0, atol=1e-9)


def test_agrees_with_skfuzzy_functions_between_universe_samples(fuzzy):
    rng = np.random.default_rng(7)
    for a, b in rng.uniform(-1.5, 1.5, size=(100, 2)):
        expected = skfuzzy_functions(fuzzy, a, b)
        assert fuzzy.evaluate(np.array([a]), np.array([b]))[0] == pytest.approx(expected, abs=1e-9)


def test_rule_table_is_read_rows_s_columns_sdot(fuzzy):
    """Cells whose transpose differs: (S=NM, Ṡ=Z) is PS but (S=Z, Ṡ=NM) is PM, and
    (S=PB, Ṡ=NS) is NM but (S=NS, Ṡ=PB) is NS."""
    s = np.array([-1.0, 0.0, 1.5, -0.5])
    sd = np.array([0.0, -1.0, -0.5, 1.5])
    np.testing.assert_allclose(fuzzy.evaluate(s, sd), [0.49, 0.88, -0.88, -0.49], atol=0.01)


def test_printed_table_is_not_odd_symmetric(fuzzy):
    """Why the controller uses the odd part: the table as printed biases the origin."""
    assert fuzzy.evaluate(np.zeros(1), np.zeros(1))[0] == pytest.approx(0.054, abs=0.002)


def test_inputs_outside_the_universe_are_clipped(fuzzy):
    big = fuzzy.evaluate(np.array([9.0, -9.0]), np.array([9.0, -9.0]))
    edge = fuzzy.evaluate(np.array([1.5, -1.5]), np.array([1.5, -1.5]))
    np.testing.assert_array_equal(big, edge)


def _psi_grid(fuzzy, n=61):
    x = np.linspace(*UNIVERSE, n)
    s, sd = np.meshgrid(x, x, indexing="ij")
    return s, sd, fuzzy.switching(s.ravel(), sd.ravel()).reshape(s.shape)


def test_switching_shape_is_odd_and_zero_at_the_origin(fuzzy):
    psi = _psi_grid(fuzzy)[2]
    np.testing.assert_allclose(psi, -psi[::-1, ::-1], atol=1e-12)
    assert fuzzy.switching(np.zeros(1), np.zeros(1))[0] == pytest.approx(0.0, abs=1e-12)


def test_switching_shape_is_bounded_and_saturates_like_sign(fuzzy):
    psi = _psi_grid(fuzzy)[2]
    assert psi.min() >= -1.0 and psi.max() <= 1.0
    corners = fuzzy.switching(np.array([1.5, -1.5, 5.0]), np.array([1.5, -1.5, 5.0]))
    np.testing.assert_allclose(corners, [1.0, -1.0, 1.0], atol=1e-12)


def test_switching_shape_has_the_sign_of_s_where_reaching_must_be_enforced(fuzzy):
    """Wherever S·Ṡ >= 0 (S not already returning), sign(ψ) = sign(S): V̇ = -k S ψ < 0."""
    s, sd, psi = _psi_grid(fuzzy)
    region = (s * sd >= 0) & (np.abs(s) > 1e-9)
    assert np.all(np.sign(psi[region]) == np.sign(s[region]))


def test_switching_shape_increases_with_s(fuzzy):
    """Strictly along Ṡ = 0; elsewhere up to the ripples (≤ 2.2 % of full scale) that
    max-aggregation of Gaussian sets leaves."""
    x = np.linspace(-1.5, 1.5, 301)
    on_axis = fuzzy.switching(x, np.zeros_like(x))
    assert np.all(np.diff(on_axis) > 0)
    psi = _psi_grid(fuzzy)[2]
    assert np.diff(psi, axis=0).min() > -0.025


def test_batch_equals_single_evaluations(fuzzy):
    rng = np.random.default_rng(3)
    s, sd = rng.uniform(-2, 2, (2, 6))
    batch = fuzzy.switching(s, sd)
    single = [fuzzy.switching(s[i : i + 1], sd[i : i + 1])[0] for i in range(6)]
    np.testing.assert_array_equal(batch, single)


def test_six_channel_evaluation_is_cheap(fuzzy):
    s, sd = np.random.default_rng(0).uniform(-1.5, 1.5, (2, 6))
    fuzzy.switching(s, sd)
    per_call = min(timeit.repeat(lambda: fuzzy.switching(s, sd), number=2000, repeat=5)) / 2000
    assert per_call < 60e-6  # ~12 µs on a 2-core x86-64; loose for loaded CI machines


def test_bad_construction_is_refused():
    with pytest.raises(ValueError, match="sigma"):
        FuzzySystem(sigma=0.0)
    with pytest.raises(ValueError, match="7x7"):
        FuzzySystem(rules=RULES[:6])
