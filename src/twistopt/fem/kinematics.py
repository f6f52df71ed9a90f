"""Closed-form 3x3 kinematics for the element kernels (see twistopt.tensor)."""
from twistopt.tensor import cofactor3, det3, det3_hessian, inv3

__all__ = ["det3", "cofactor3", "det3_hessian", "inv3"]
