"""Block machinery: graded spacing and transfinite interpolation in weight space."""
import numpy as np
import pytest

from twistopt.mesh.blocks import BlockBuilder, graded_spacing


@pytest.mark.parametrize("cluster", ["start", "end", "both"])
@pytest.mark.parametrize("m,ratio", [(1, 1.0), (4, 1.0), (5, 3.0), (6, 2.0)])
def test_graded_spacing(m, ratio, cluster):
    t = graded_spacing(m, ratio, cluster)
    assert t.shape == (m + 1,) and t[0] == 0.0 and t[-1] == 1.0
    h = np.diff(t)
    assert np.all(h > 0)
    if m > 1:
        assert h.max() / h.min() == pytest.approx(ratio, rel=1e-12)
    if ratio > 1 and cluster == "start":
        assert np.argmin(h) == 0
    if ratio > 1 and cluster == "end":
        assert np.argmin(h) == m - 1
    if cluster == "both":
        np.testing.assert_allclose(h, h[::-1], rtol=1e-12)


@pytest.mark.parametrize("bad", [dict(m=0), dict(m=2.5), dict(ratio=0.9), dict(ratio=np.nan), dict(cluster="mid")])
def test_graded_spacing_rejects(bad):
    kw = dict(m=3, ratio=2.0, cluster="start") | bad
    with pytest.raises(ValueError, match=next(iter(bad))):
        graded_spacing(**kw)


@pytest.mark.parametrize("m", [2, 3, 4, 7, 8])
def test_power_spacing_is_one_fixed_map(m):
    """power p: t_i = g(i/m) with g(s) = s**p, mirrored for "end", per half for "both" (closed forms);
    the first element is (1/m)**p long, so the corner element shrinks like h**p over the levels."""
    s = np.arange(m + 1) / m
    p = 2.0
    np.testing.assert_allclose(graded_spacing(m, 1.0, "start", power=p), s ** p, rtol=0, atol=1e-15)
    np.testing.assert_allclose(graded_spacing(m, 1.0, "end", power=p), 1 - (1 - s) ** p, rtol=0, atol=1e-15)
    both = graded_spacing(m, 1.0, "both", power=p)
    np.testing.assert_allclose(both, 1.0 - both[::-1], rtol=0, atol=1e-15)        # symmetric
    lo = s <= 0.5
    np.testing.assert_allclose(both[lo], 0.5 * (2 * s[lo]) ** p, rtol=0, atol=1e-15)
    assert np.all(np.diff(both) > 0)
    # the same map at every m: the nodes of m are nodes of 2m
    np.testing.assert_allclose(graded_spacing(2 * m, 1.0, "both", power=p)[::2], both, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(graded_spacing(m, 1.0, "both", power=1.0), graded_spacing(m, 1.0, "both"))


@pytest.mark.parametrize("bad,match", [(dict(power=0.5), "power"), (dict(power=np.inf), "power"),
                                       (dict(power=2.0, ratio=3.0), "choose one")])
def test_power_spacing_rejects(bad, match):
    with pytest.raises(ValueError, match=match):
        graded_spacing(**(dict(m=4, ratio=1.0, cluster="both") | bad))


def test_block_reproduces_bilinear_map_and_shares_edges():
    """TFI of a quad with straight, uniformly divided edges is the bilinear map."""
    P = np.array([[0.0, 0.0], [2.0, 0.2], [2.5, 1.7], [-0.3, 1.2], [4.0, 0.5], [4.2, 2.0]])
    b = BlockBuilder(len(P))
    c = [b.control(i) for i in range(len(P))]
    t3, t2 = np.linspace(0, 1, 4), np.linspace(0, 1, 3)
    bottom, top = b.segment(c[0], c[1], t3), b.segment(c[3], c[2], t3)
    left, right = b.segment(c[0], c[3], t2), b.segment(c[1], c[2], t2)
    g1 = b.block((bottom, t3), (top, t3), (left, t2), (right, t2), tag=0)
    # second block re-uses the edge c1 -> c2 from the other side, reversed request works too
    shared = b.segment(c[2], c[1], t2)[::-1]
    np.testing.assert_array_equal(shared, right)
    g2 = b.block((b.segment(c[1], c[4], t3), t3), (b.segment(c[2], c[5], t3), t3),
                 (right, t2), (b.segment(c[4], c[5], t2), t2), tag=1)
    np.testing.assert_array_equal(g2[0, :], g1[-1, :])
    W, quads, tags = b.result()
    X = W @ P
    xi, eta = np.meshgrid(t3, t2, indexing="ij")
    bil = ((1 - xi) * (1 - eta))[..., None] * P[0] + (xi * (1 - eta))[..., None] * P[1] \
        + (xi * eta)[..., None] * P[2] + ((1 - xi) * eta)[..., None] * P[3]
    np.testing.assert_allclose(X[g1], bil, atol=1e-14)
    assert len(np.unique(np.concatenate([g1.ravel(), g2.ravel()]))) == W.shape[0]
    np.testing.assert_allclose(W.sum(axis=1), 1.0, atol=1e-14)       # partition of unity
    assert quads.shape == (12, 4) and list(np.bincount(tags)) == [6, 6]


def test_block_rejects_mismatched_counts():
    b = BlockBuilder(4)
    c = [b.control(i) for i in range(4)]
    t3, t2 = np.linspace(0, 1, 4), np.linspace(0, 1, 3)
    with pytest.raises(ValueError, match="equal element counts"):
        b.block((b.segment(c[0], c[1], t3), t3), (b.segment(c[3], c[2], t2), t2),
                (b.segment(c[0], c[3], t2), t2), (b.segment(c[1], c[2], t2), t2), tag=0)
    with pytest.raises(ValueError, match="exists with"):
        b.segment(c[1], c[0], t2)
