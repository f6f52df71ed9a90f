"""Richardson extrapolation against data with a known limit and rate."""
import math

import pytest

from twistopt.convergence import observed_rate, pareto, richardson


@pytest.mark.parametrize("p", [0.7, 1.0, 2.0, 3.3])
@pytest.mark.parametrize("h", [(1.0, 0.5, 0.25), (1.0, 1 / 2, 1 / 3), (0.3, 0.2, 0.07)])
def test_recovers_rate_and_limit_of_power_law(p, h):
    q_star, C = 4.837, -1.9
    q = [q_star + C * hi ** p for hi in h]
    r = richardson(q, h)
    assert r["rate"] == pytest.approx(p, rel=1e-9)
    assert not r["rate_assumed"]
    assert r["value"] == pytest.approx(q_star, rel=1e-10)
    assert r["error_bar"] == pytest.approx(abs(C) * h[-1] ** p, rel=1e-8)


def test_non_monotone_data_assume_rate_two_and_say_so():
    h = (1.0, 0.5, 0.25)
    q = [1.0, 1.2, 1.1]                          # oscillates: no rate brackets it
    assert observed_rate(q, h) is None
    r = richardson(q, h)
    assert r["rate_assumed"] and r["rate"] == 2.0
    assert r["value"] == pytest.approx(1.1 + (1.1 - 1.2) / 3.0)


def test_uses_the_three_finest_levels():
    h = (2.0, 1.0, 0.5, 0.25)
    q = [99.0] + [1.0 + 0.5 * hi ** 2 for hi in h[1:]]    # the coarsest level is off the curve
    assert richardson(q, h)["value"] == pytest.approx(1.0, rel=1e-12)


def test_pareto_front_keeps_only_non_dominated_points():
    pts = [(1.0, 0.5), (2.0, 0.6), (3.0, 0.1), (0.5, 0.9), (4.0, 0.1), (5.0, 0.01)]
    assert pareto(pts) == [3, 0, 2, 5]
    assert all(math.isfinite(pts[i][1]) for i in pareto(pts))
