"""The design optimiser on synthetic objectives with known optima: both methods, bounds,
the minimum-moment constraint (augmented Lagrangian), enumeration over n, and resume
after an interruption (same answer as an uninterrupted run)."""
import json

import numpy as np
import pytest

import twistopt  # noqa: F401
from twistopt.design.driver import DesignSettings, Interrupted, optimise
from twistopt.design.objectives import Evaluation
from twistopt.design.optimizers import make_optimizer
from twistopt.design.space import DesignSpace, edge_for_area, polygon_area

SPACE = DesignSpace(strip_aspect=(0.5, 1.5), strip_fraction=(0.3, 0.7), length_ratio=(5.0, 5.0),
                    core_area=4e-8)


class Synthetic:
    """J(z) = c_n - |z - z*_n|^2 (max at z*_n), |M|(z) = 1 + z_1 (N m, linear)."""
    model_kind = "synthetic"

    def __init__(self, n, target, peak):
        self.n, self.target, self.peak, self.calls = n, np.asarray(target, float), peak, 0

    def evaluate(self, z, update_warm=True):
        self.calls += 1
        z = np.asarray(z, float)
        r = z - self.target
        d = np.asarray(SPACE.design_vector(self.n, z))
        m = 1.0 + z[1]
        return Evaluation(self.peak - r @ r, -2 * r, m, np.array([0.0, 1.0]), self.peak - r @ r, 0.0, -m, d)

    def state(self):
        return dict(calls=self.calls)

    def restore(self, blob):
        self.calls = blob["calls"]


def _factory(n):
    # the best polygon is n = 5 (largest peak); each n has its own interior optimum
    return Synthetic(n, [0.2 + 0.1 * (n - 3), 0.3], {3: 1.0, 4: 2.0, 5: 3.0, 6: 2.5}[n])


@pytest.mark.parametrize("method, iters", [("lbfgsb", 30), ("adam", 400)])
def test_optimizers_find_known_box_optimum(method, iters):
    # Rosenbrock with the unconstrained minimum (1, 1) outside the box: optimum on x0 = 0.8
    def f(x):
        v = (1 - x[0]) ** 2 + 100 * (x[1] - x[0] ** 2) ** 2
        return v, np.array([-2 * (1 - x[0]) - 400 * x[0] * (x[1] - x[0] ** 2), 200 * (x[1] - x[0] ** 2)])
    opts = dict(learning_rate=0.02) if method == "adam" else {}
    opt = make_optimizer(method, f, [-2.0, -2.0], [0.8, 2.0], tol=1e-9, **opts)
    x, s = opt.init([-1.0, 1.0])
    for _ in range(iters * 10):
        x, s = opt.step(x, s)
        if opt.converged(x, s):
            break
    np.testing.assert_allclose(np.asarray(x), [0.8, 0.64], atol=1e-5)
    assert opt.converged(x, s)


@pytest.mark.parametrize("method", ["lbfgsb", "adam"])
def test_enumeration_recovers_synthetic_optimum(method):
    st = DesignSettings(polygons=(3, 4, 5, 6), method=method, max_iterations=40 if method == "lbfgsb" else 600,
                        tol=1e-8, learning_rate=0.02)
    res = optimise(_factory, SPACE, st)
    assert res["best"]["polygon"] == 5
    for r in res["per_n"]:
        np.testing.assert_allclose(r["z"], [0.2 + 0.1 * (r["polygon"] - 3), 0.3], atol=1e-4)
        # equal core area: the edge is tied to n
        assert polygon_area(r["polygon"], r["design"][0]) == pytest.approx(4e-8, rel=1e-12)
        assert r["objective"] >= r["start"]["objective"]            # never worse than the paper's start


@pytest.mark.parametrize("method", ["lbfgsb", "adam"])
def test_minimum_moment_constraint_holds_at_optimum(method):
    # |M| = 1 + z1 >= 1.5 cuts off the unconstrained optimum z1 = 0.3: the optimum is z1 = 0.5
    st = DesignSettings(polygons=(4,), method=method, max_iterations=60 if method == "lbfgsb" else 800,
                        tol=1e-9, learning_rate=0.01, min_strip_moment=1.5, penalty=100.0,
                        outer_iterations=8, constraint_tol=1e-3)
    r = optimise(_factory, SPACE, st)["best"]
    assert r["constraint_satisfied"]
    assert abs(r["strip_moment_Nm"]) >= 1.5 * (1 - 1e-3)
    np.testing.assert_allclose(r["z"], [0.3, 0.5], atol=2e-3)
    assert r["multiplier"] > 0                                 # the constraint is active


def test_infeasible_constraint_is_reported_violated():
    st = DesignSettings(polygons=(4,), max_iterations=20, min_strip_moment=10.0, outer_iterations=2)
    r = optimise(_factory, SPACE, st)
    assert not r["any_feasible"] and not r["best"]["constraint_satisfied"]


@pytest.mark.parametrize("method, k", [("lbfgsb", 8), ("adam", 5)])
def test_resume_after_interruption_gives_same_answer(tmp_path, method, k):
    st = DesignSettings(polygons=(3, 4), method=method, max_iterations=6, learning_rate=0.05,
                        min_strip_moment=1.45, penalty=50.0, outer_iterations=3, tol=1e-12)
    ref = optimise(_factory, SPACE, st, tmp_path / "ref")
    count = dict(i=0)

    def boom(row):
        count["i"] += 1
        if count["i"] == k:
            raise Interrupted("injected")

    with pytest.raises(Interrupted):
        optimise(_factory, SPACE, st, tmp_path / "run", on_iteration=boom)
    ck = json.loads((tmp_path / "run" / "checkpoint.json").read_text())
    assert len(ck["history"]) == k                  # nothing after the k-th iteration was lost
    res = optimise(_factory, SPACE, st, tmp_path / "run")
    assert res["history"] == ref["history"]          # the same iterations, bit for bit
    assert res["per_n"] == ref["per_n"]
    assert (tmp_path / "run" / "history.csv").read_text() == (tmp_path / "ref" / "history.csv").read_text()


def test_checkpoint_of_other_problem_is_refused(tmp_path):
    optimise(_factory, SPACE, DesignSettings(polygons=(4,), max_iterations=2), tmp_path)
    with pytest.raises(ValueError, match="different problem"):
        optimise(_factory, SPACE, DesignSettings(polygons=(4,), max_iterations=3), tmp_path)


@pytest.mark.parametrize("kw, word", [
    (dict(polygons=(2, 4)), "polygons"), (dict(method="bfgs"), "method"),
    (dict(max_iterations=0), "max_iterations"), (dict(min_strip_moment=-1.0), "min_strip_moment")])
def test_bad_settings_raise(kw, word):
    with pytest.raises(ValueError, match=word):
        DesignSettings(**kw)


@pytest.mark.parametrize("kw, word", [
    (dict(strip_fraction=(0.3, 1.2)), "strip_fraction"), (dict(offset_ratio=(0.0, 0.1)), "offset_ratio"),
    (dict(core_area=None), "core_area"), (dict(strip_aspect=(2.0, 1.0)), "strip_aspect")])
def test_bad_space_raises(kw, word):
    with pytest.raises(ValueError, match=word):
        DesignSpace(**kw)


def test_equal_area_edge_closed_form():
    # square of area A has a = sqrt(A); hexagon: A = 3 sqrt(3)/2 a^2
    assert edge_for_area(4, 4e-8) == pytest.approx(2e-4, rel=1e-14)
    assert edge_for_area(6, 1.0) == pytest.approx(np.sqrt(2.0 / (3.0 * np.sqrt(3.0))), rel=1e-14)
