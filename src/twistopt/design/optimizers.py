"""Box-constrained minimisers behind one thin, checkpointable interface.

Design: the objective is a HOST function ``value_and_grad(x [k]) -> (float, [k])``
(it runs sparse solvers and its own jitted JAX programs, so it cannot be traced).
jaxopt's L-BFGS-B runs with ``jit=False``: its iteration and zoom line search are
Python loops that call the objective eagerly.  (It was lifted into a jitted
``update`` with ``jax.pure_callback``: the objective's own JAX programs then ran
from inside an XLA program's callback, and a CI run deadlocked there -- every
thread waiting, the callback's nested execution never scheduled.)  An optimiser is a
pair of pure steps on a PyTree state, driven one iteration at a time by the
caller, so the caller can print progress, write history and checkpoint after
every iteration:

    opt = make_optimizer("lbfgsb", value_and_grad, lower, upper)
    x, state = opt.init(x0)
    x, state = opt.step(x, state)           # one iteration
    opt.converged(state); opt.value(state)
    blob = opt.dump(x, state); x, state = opt.load(blob, x0)   # JSON-able round trip

``"lbfgsb"``: jaxopt.LBFGSB (box constraints native).  ``"adam"``: optax.adam
followed by projection onto the box (projected gradient); its convergence test is
the norm of the projected gradient step, like L-BFGS-B's.
"""
from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

METHODS = ("lbfgsb", "adam")


def _checked(value_and_grad: Callable, k: int, counter: dict) -> Callable:
    """The host (value, grad) as JAX arrays, counted, with non-finite results refused."""
    def fun(x):
        counter["evaluations"] = counter.get("evaluations", 0) + 1
        # jaxopt's branches run under jax.disable_jit() when jit=False: the objective's own programs
        # must stay compiled (eager, a reduced solve took minutes)
        with jax.disable_jit(False):
            v, g = value_and_grad(np.asarray(x, dtype=np.float64))
        g = np.asarray(g, dtype=np.float64).reshape(k)
        if not (np.isfinite(v) and np.all(np.isfinite(g))):
            raise FloatingPointError(f"objective returned a non-finite value/gradient at x = {np.asarray(x)}")
        return jnp.float64(v), jnp.asarray(g)

    return fun


def _projected_gradient_norm(x, g, lower, upper):
    return float(np.linalg.norm(np.clip(x - g, lower, upper) - x, ord=np.inf))


class _Base:
    def __init__(self, value_and_grad, lower, upper, tol):
        self.lower = np.asarray(lower, dtype=np.float64)
        self.upper = np.asarray(upper, dtype=np.float64)
        if self.lower.shape != self.upper.shape or self.lower.ndim != 1:
            raise ValueError(f"lower/upper must be 1-D of equal shape, got {self.lower.shape}, {self.upper.shape}")
        if np.any(self.lower > self.upper):
            raise ValueError(f"lower must be <= upper, got {self.lower} and {self.upper}")
        if not tol > 0:
            raise ValueError(f"tol = {tol!r} must be > 0")
        self.tol = float(tol)
        self.counter: dict = {}
        self.k = self.lower.size
        self._host = value_and_grad

    def dump(self, x, state) -> dict:
        """JSON-able snapshot (exact: floats round-trip through repr)."""
        return dict(x=np.asarray(x).tolist(),
                    leaves=[np.asarray(v).tolist() for v in jax.tree_util.tree_leaves(state)])

    def load(self, blob: dict, x0):
        """(x, state) from `dump`; x0 gives the state's structure."""
        _, template = self.init(x0, evaluate=False)
        leaves, treedef = jax.tree_util.tree_flatten(template)
        if len(leaves) != len(blob["leaves"]):
            raise ValueError(f"checkpoint has {len(blob['leaves'])} state leaves, expected {len(leaves)}")
        new = [jnp.asarray(np.asarray(v, dtype=t.dtype).reshape(t.shape))
               for v, t in zip(blob["leaves"], leaves)]
        return jnp.asarray(blob["x"], jnp.float64), jax.tree_util.tree_unflatten(treedef, new)


class LbfgsbOptimizer(_Base):
    """jaxopt.LBFGSB on the host objective (one `step` = one L-BFGS-B iteration)."""
    method = "lbfgsb"

    def __init__(self, value_and_grad, lower, upper, *, tol=1e-6, history_size=10, maxls=20):
        super().__init__(value_and_grad, lower, upper, tol)
        import jaxopt

        def lbfgsb(fun):
            return jaxopt.LBFGSB(fun=fun, value_and_grad=True, tol=self.tol, maxiter=10 ** 6,
                                 history_size=history_size, maxls=maxls, jit=False)

        self._fun = _checked(value_and_grad, self.k, self.counter)
        self._solver = lbfgsb(self._fun)
        # the state's structure without an objective call (`load`): the same solver on a traceable stand-in
        self._template = lbfgsb(lambda z: (jnp.sum(0.0 * z), 0.0 * z))
        self._bounds = (jnp.asarray(self.lower), jnp.asarray(self.upper))
        self._update = self._solver.update

    def init(self, x0, evaluate: bool = True):
        x = jnp.clip(jnp.asarray(x0, jnp.float64), *self._bounds)
        if not evaluate:   # structure only (for `load`): no objective call
            return x, jax.eval_shape(lambda z: self._template.init_state(z, self._bounds), x)
        return x, self._solver.init_state(x, self._bounds)

    def step(self, x, state):
        out = self._update(x, state, self._bounds)
        return out.params, out.state

    def value(self, state) -> float:
        return float(state.value)

    def gradient(self, state) -> np.ndarray:
        return np.asarray(state.grad)

    def converged(self, x, state) -> bool:
        return float(state.error) <= self.tol

    def failed(self, state) -> bool:
        return bool(state.failed_linesearch)


class AdamState(tuple):
    pass


class AdamOptimizer(_Base):
    """optax.adam + projection onto the box; state = (optax state, value, grad)."""
    method = "adam"

    def __init__(self, value_and_grad, lower, upper, *, learning_rate=0.05, tol=1e-6):
        super().__init__(value_and_grad, lower, upper, tol)
        import optax

        if not learning_rate > 0:
            raise ValueError(f"learning_rate = {learning_rate!r} must be > 0")
        self._opt = optax.adam(learning_rate)

    def _evaluate(self, x):
        self.counter["evaluations"] = self.counter.get("evaluations", 0) + 1
        v, g = self._host(np.asarray(x, dtype=np.float64))
        if not (np.isfinite(v) and np.all(np.isfinite(g))):
            raise FloatingPointError(f"objective returned a non-finite value/gradient at x = {np.asarray(x)}")
        return jnp.float64(v), jnp.asarray(g, jnp.float64)

    def init(self, x0, evaluate: bool = True):
        x = jnp.clip(jnp.asarray(x0, jnp.float64), self.lower, self.upper)
        if not evaluate:
            return x, (self._opt.init(x), jnp.float64(0.0), jnp.zeros_like(x))
        v, g = self._evaluate(x)
        return x, (self._opt.init(x), v, g)

    def step(self, x, state):
        opt_state, _, g = state
        updates, opt_state = self._opt.update(g, opt_state, x)
        x = jnp.clip(x + updates, self.lower, self.upper)
        v, g = self._evaluate(x)
        return x, (opt_state, v, g)

    def value(self, state) -> float:
        return float(state[1])

    def gradient(self, state) -> np.ndarray:
        return np.asarray(state[2])

    def converged(self, x, state) -> bool:
        return _projected_gradient_norm(np.asarray(x), np.asarray(state[2]), self.lower, self.upper) <= self.tol

    def failed(self, state) -> bool:
        return False


def make_optimizer(method: str, value_and_grad: Callable, lower, upper, **options):
    """An optimiser of ``method`` in METHODS for a host (value, grad) function on a box."""
    if method == "lbfgsb":
        return LbfgsbOptimizer(value_and_grad, lower, upper, **options)
    if method == "adam":
        return AdamOptimizer(value_and_grad, lower, upper, **options)
    raise ValueError(f"method = {method!r} is not available (allowed: {', '.join(METHODS)})")
