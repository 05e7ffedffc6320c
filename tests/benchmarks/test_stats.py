import numpy as np
import pytest

from benchmarks.stats import MeanCI, bootstrap_mean_ci


@pytest.fixture
def np_rng():
    return np.random.default_rng(1234)


def test_interval_contains_the_mean(np_rng):
    x = np_rng.normal(0.6, 0.1, size=40)
    ci = bootstrap_mean_ci(x)
    assert isinstance(ci, MeanCI)
    assert ci.mean == pytest.approx(x.mean()) and ci.n == 40
    assert ci.low < ci.mean < ci.high


def test_two_values_by_hand():
    # Resample means of [0, 1] are 0, 1/2, 1 with probabilities 1/4, 1/2, 1/4:
    # the 2.5 % and 97.5 % points are 0 and 1, the 30 % and 70 % points both 1/2.
    assert bootstrap_mean_ci([0.0, 1.0]) == MeanCI(0.5, 0.0, 1.0, 2)
    assert bootstrap_mean_ci([0.0, 1.0], confidence=0.4) == MeanCI(0.5, 0.5, 0.5, 2)


def test_interval_shrinks_with_more_samples(np_rng):
    x = np_rng.normal(0.0, 1.0, size=1000)
    small, large = bootstrap_mean_ci(x[:10]), bootstrap_mean_ci(x)
    # width scales as 1 / sqrt(n): 2 * 1.96 / sqrt(n) for unit variance
    assert large.high - large.low < 0.25 * (small.high - small.low)
    assert large.high - large.low == pytest.approx(2 * 1.96 / np.sqrt(1000), rel=0.1)


def test_same_seed_same_interval_other_seed_other_interval(np_rng):
    x = np_rng.uniform(size=25)
    assert bootstrap_mean_ci(x, seed=7) == bootstrap_mean_ci(x, seed=7)
    assert bootstrap_mean_ci(x, seed=7) != bootstrap_mean_ci(x, seed=8)


def test_agrees_with_scipy_percentile_bootstrap(np_rng):
    scipy_stats = pytest.importorskip("scipy.stats")
    x = np_rng.exponential(size=60)
    ours = bootstrap_mean_ci(x, n_resamples=20_000)
    ref = scipy_stats.bootstrap((x,), np.mean, n_resamples=20_000, method="percentile",
                                confidence_level=0.95, rng=np.random.default_rng(0))
    width = ours.high - ours.low
    assert ours.low == pytest.approx(ref.confidence_interval.low, abs=0.03 * width)
    assert ours.high == pytest.approx(ref.confidence_interval.high, abs=0.03 * width)


def test_higher_confidence_wider_interval(np_rng):
    x = np_rng.normal(size=30)
    narrow, wide = bootstrap_mean_ci(x, confidence=0.5), bootstrap_mean_ci(x, confidence=0.99)
    assert wide.low < narrow.low < narrow.high < wide.high


@pytest.mark.parametrize("values, expected", [
    ([0.7], MeanCI(0.7, 0.7, 0.7, 1)),
    ([2.0, 2.0, 2.0], MeanCI(2.0, 2.0, 2.0, 3)),
])
def test_degenerate_samples(values, expected):
    assert bootstrap_mean_ci(values) == expected


def test_nan_policy():
    with pytest.raises(ValueError, match="1 NaN of 3"):
        bootstrap_mean_ci([1.0, np.nan, 2.0])
    ci = bootstrap_mean_ci([1.0, np.nan, 1.0], nan_policy="omit")
    assert ci == MeanCI(1.0, 1.0, 1.0, 2)


@pytest.mark.parametrize("kwargs, match", [
    (dict(values=[]), "empty"),
    (dict(values=[1.0, np.inf]), "finite"),
    (dict(values=[1.0], confidence=1.0), "confidence"),
    (dict(values=[1.0], n_resamples=0), "n_resamples"),
    (dict(values=[1.0], nan_policy="drop"), "nan_policy"),
])
def test_rejects_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        bootstrap_mean_ci(**kwargs)
