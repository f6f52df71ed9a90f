"""Solvers on callables and arrays: linear, Newton, load stepping, implicit gradients.

Never imports twistopt.fem: everything here works on flat state vectors,
CSR patterns and user-supplied JAX functions.
"""
from .implicit import adjoint_vjp, equilibrium_map, implicit_gradient
from .linear import BACKENDS, LinearSolveError, analyse, pardiso_available
from .newton import NewtonResult, newton
from .stepping import (EquilibriumProblem, PathResult, SolveFailure, StepRecord,
                       equilibrium_problem, load_path)

__all__ = ["adjoint_vjp", "equilibrium_map", "implicit_gradient", "BACKENDS",
           "LinearSolveError", "analyse", "pardiso_available", "NewtonResult", "newton",
           "EquilibriumProblem", "PathResult", "SolveFailure", "StepRecord",
           "equilibrium_problem", "load_path"]
