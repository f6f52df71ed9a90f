"""The blocked-end scene (STUDIES.md "blocked end"): free until the end has turned block_at,
then held.  The step that reaches block_at goes past it (a snap can jump over it); the end is
turned back to exactly block_at and the state at that T re-solved.  Coarse square, one 2 K step.
"""
import pytest

from twistopt.config import load_config
from twistopt.models.full3d import simulate, spec_from_config


@pytest.fixture(scope="module")
def spec():
    return spec_from_config(load_config(None, overrides=["mesh.refinement=1"]))


def _ramp(spec, block_at=None):
    return simulate(spec, 290.0, 292.0, block_at=block_at, step=2.0, max_step=2.0, min_step=0.01)


@pytest.fixture(scope="module")
def free(spec):
    res = _ramp(spec)
    assert res["history"][-1]["twist"] > 1e-3           # the square twists on heating
    return res["history"][-1]


@pytest.fixture(scope="module")
def held(spec, free):
    """Blocked at 80 % and 90 % of the twist the free step reaches."""
    return {f: _ramp(spec, f * free["twist"]) for f in (0.8, 0.9)}


@pytest.mark.parametrize("fraction", [0.8, 0.9])
def test_the_end_is_held_at_exactly_block_at(held, free, fraction):
    target = fraction * free["twist"]
    res = held[fraction]
    last = res["history"][-1]
    assert res["blocked_at"]["T"] == 292.0 and res["blocked_at"]["free_twist"] == pytest.approx(free["twist"], rel=1e-9)
    assert last["T"] == 292.0 and len(res["history"]) == 2            # the held state replaced the free one
    assert last["twist"] == pytest.approx(target, rel=1e-10)
    assert "turned back" in res["message"]
    assert free["reaction_moment"] == 0.0 and last["reaction_moment"] != 0.0


def test_the_reaction_moment_is_linear_in_the_end_turned_back(held):
    """Holding the end short of the free twist by d needs a reaction M = -k d for small d (k: the
    rod's torsional stiffness in that state; zero turn, zero moment): twice the turn, twice the
    moment.  A turn applied other than as a rotation of the end would break the proportion."""
    m = {f: r["history"][-1]["reaction_moment"] for f, r in held.items()}
    assert m[0.8] / m[0.9] == pytest.approx(2.0, rel=0.05)


def test_a_block_angle_never_reached_leaves_the_ramp_free(spec, free):
    res = _ramp(spec, 2.0 * free["twist"])
    assert res["blocked_at"] is None and res["history"][-1]["twist"] == pytest.approx(free["twist"], rel=1e-9)
