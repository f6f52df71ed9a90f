"""Independent 1-D reference for the gel shell on a rigid pillar (STUDIES.md item 3).

Design: plain numpy/scipy, sharing no code with twistopt's gel kernels or FE core. A long
gel jacket R_i <= R <= R_o (reference = free-swollen state at T0 and the run's pH) deforms
axisymmetrically in plane strain: r(R), with dry-state principal stretches

    lam_r = lam0 r'(R),  lam_t = lam0 r/R,  lam_z = lam0.

The principal derivatives of MODEL.md's energy per dry volume are written by hand from the
closed-form Cauchy stress sigma_i = (NkT/J)(lam_i^2 - 1) - Pi_osm:

    S_i = dW/dlam_i = NkT (lam_i - 1/lam_i) - Pi_osm J/lam_i,

and the radial equilibrium d/dR (R S_r) = S_t becomes a second-order ODE for r(R), solved
by scipy's solve_bvp with r(R_i) = R_i (bonded to the rigid pillar) and S_r(R_o) = 0 (free
outer surface). The second derivatives of W that the ODE needs are hand-derived too (the
Donnan ratio's dr/dJ by implicit differentiation of its scalar equation). A temperature
ramp is a sequence of BVPs, each started from the previous solution.
Units: SI; stresses in Pa.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.integrate import solve_bvp

K_B = 1.380649e-23   # J/K
N_A = 6.02214076e23  # 1/mol


class GelConstants(NamedTuple):
    """MODEL.md gel constants as plain floats (same meaning as twistopt's GelParams)."""
    Nv: float = 0.01
    v: float = 1e-28
    A0: float = -12.947
    B0: float = 0.04496
    A1: float = 17.92
    B1: float = -0.0569
    f: float = 0.05
    pKa: float = 4.3
    c_salt: float = 1e-3


class Gel1D:
    """Osmotic pressure and principal-stretch derivatives of the gel at one (T, pH)."""

    def __init__(self, c: GelConstants, mixing: str, T: float, pH: float):
        if mixing not in ("truncated", "exact"):
            raise ValueError(f"mixing = {mixing!r} is not allowed; allowed: 'truncated', 'exact'")
        self.c, self.mixing, self.T, self.pH = c, mixing, float(T), float(pH)
        self.kT_v = K_B * self.T / c.v
        self.NkT = c.Nv * self.kT_v
        self.cH0 = 10.0 ** (-pH)                              # mol/L
        self.Ka = 10.0 ** (-c.pKa)                            # mol/L
        self.n0 = (c.c_salt + self.cH0) * 1e3 * N_A           # bath co-ions per m^3
        self.chi0 = c.A0 + c.B0 * self.T
        self.chi1 = c.A1 + c.B1 * self.T

    # -- Donnan ratio r(J) and its implicit derivative (vectorised over J)
    def _h(self, r, J):
        return self.n0 * (r - 1.0 / r) - self.c.f / (self.c.v * J) * self.Ka / (self.Ka + r * self.cH0)

    def donnan(self, J):
        """Donnan ratio r >= 1 of the gel at J [any shape]: bisection on ln r (monotone residual)."""
        J = np.asarray(J, dtype=float)
        lo = np.zeros_like(J)
        hi = np.full_like(J, 1.0)
        while np.any(self._h(np.exp(hi), J) < 0.0):
            hi = np.where(self._h(np.exp(hi), J) < 0.0, 2.0 * hi, hi)
        for _ in range(200):                      # halvings until the bracket stops shrinking
            mid = 0.5 * (lo + hi)
            neg = self._h(np.exp(mid), J) < 0.0
            lo, hi = np.where(neg, mid, lo), np.where(neg, hi, mid)
        return np.exp(0.5 * (lo + hi))

    def _ion(self, J):
        """(Pi_ion, dPi_ion/dJ) [Pa, Pa]."""
        r = self.donnan(J)
        acid = self.c.f / (self.c.v * J)
        den = self.Ka + r * self.cH0
        h_J = acid / J * self.Ka / den
        h_r = self.n0 * (1.0 + 1.0 / r**2) + acid * self.Ka * self.cH0 / den**2
        dr = -h_J / h_r
        pi = K_B * self.T * self.n0 * (r + 1.0 / r - 2.0)
        return pi, K_B * self.T * self.n0 * (1.0 - 1.0 / r**2) * dr

    def _mu(self, phi):
        """(mu_mix, dmu_mix/dphi) [-] of MODEL.md."""
        c0, c1 = self.chi0, self.chi1
        if self.mixing == "truncated":
            mu = (c0 - c1 - 0.5) * phi**2 + (2 * c1 - 1 / 3) * phi**3 - phi**4
            dmu = 2 * (c0 - c1 - 0.5) * phi + 3 * (2 * c1 - 1 / 3) * phi**2 - 4 * phi**3
        else:
            mu = np.log1p(-phi) + phi + (c0 - c1) * phi**2 + 2 * c1 * phi**3
            dmu = -1.0 / (1.0 - phi) + 1.0 + 2 * (c0 - c1) * phi + 6 * c1 * phi**2
        return mu, dmu

    def osmotic(self, J):
        """(Pi_osm, dPi_osm/dJ) [Pa]: Pi_osm = -(kT/v) mu_mix(1/J) + Pi_ion(J)."""
        J = np.asarray(J, dtype=float)
        mu, dmu = self._mu(1.0 / J)
        pi, dpi = self._ion(J)
        return -self.kT_v * mu + pi, self.kT_v * dmu / J**2 + dpi

    def derivatives(self, lam):
        """S = dW/dlam_i [3, ...] and H = d2W/dlam_i dlam_j [3, 3, ...] (Pa) at principal
        stretches lam [3, ...] (from dry)."""
        lam = np.asarray(lam, dtype=float)
        J = np.prod(lam, axis=0)
        p, dp = self.osmotic(J)
        w1, w2 = -p, -dp                                      # W_vol'(J), W_vol''(J)
        g = J / lam                                           # dJ/dlam_i
        S = self.NkT * (lam - 1.0 / lam) + w1 * g
        H = w2 * g[:, None] * g[None, :] + w1 * J / (lam[:, None] * lam[None, :])
        for i in range(3):
            H[i, i] = self.NkT * (1.0 + 1.0 / lam[i] ** 2) + w2 * g[i] ** 2
        return S, H

    def cauchy(self, lam):
        """Principal Cauchy stresses [3, ...] (Pa): sigma_i = (NkT/J)(lam_i^2 - 1) - Pi_osm."""
        lam = np.asarray(lam, dtype=float)
        J = np.prod(lam, axis=0)
        return self.NkT / J * (lam**2 - 1.0) - self.osmotic(J)[0]


def free_stretch(c: GelConstants, mixing: str, T: float, pH: float, lam_guess: float = 3.0) -> float:
    """Swollen free-swelling stretch from dry at (T, pH): sigma(lam I) = 0, Newton from lam_guess.

    Used only for the reference state at T0, where the swollen root is unique.
    """
    gel = Gel1D(c, mixing, T, pH)
    lam = lam_guess
    for _ in range(100):
        S, H = gel.derivatives(np.full(3, lam))
        step = float(S[0] / H[0].sum())
        lam = max(lam - step, 0.5 * lam + 0.5 * (1.0 + 1e-9))
        if abs(step) < 1e-15 * lam:
            return lam
    raise RuntimeError(f"free_stretch: no convergence at T = {T} K, pH {pH} (last lam {lam})")


class PillarReferenceResult(NamedTuple):
    temperatures: np.ndarray    # [nt] K
    outer_ratio: np.ndarray     # r(R_o)/R_o [nt]
    hoop_pillar: np.ndarray     # Cauchy sigma_tt at R = R_i [nt] (Pa)
    solutions: list             # scipy BVP solutions, one per T (r/R_i as a function of R/R_i)
    lam0: float
    lost_ellipticity_K: float | None   # first requested T where the radial problem is not elliptic
    message: str


def _solve_one(gel: Gel1D, lam0: float, ratio: float, guess, tol: float):
    def stretches(s, y):
        return np.array([lam0 * y[1], lam0 * y[0] / s, np.full_like(y[0], lam0)])

    def rhs(s, y):
        lam = stretches(s, y)
        S, H = gel.derivatives(lam)
        if not np.all(H[0, 0] > 0.0):
            k = int(np.argmin(H[0, 0]))
            raise RuntimeError(f"pillar reference: d2W/dlam_r2 = {H[0, 0][k]:.3e} <= 0 at R/R_i = {s[k]:.4f}, "
                               f"T = {gel.T} K: the radial problem lost ellipticity")
        return np.vstack([y[1], ((S[1] - S[0]) / s - H[0, 1] * lam0 * (y[1] - y[0] / s) / s) / (H[0, 0] * lam0)])

    def bc(ya, yb):
        S_out, _ = gel.derivatives(stretches(ratio, yb))
        return np.array([ya[0] - 1.0, S_out[0] / gel.NkT])

    s, y = guess
    sol = solve_bvp(rhs, bc, s, y, tol=tol, max_nodes=20000)
    if not sol.success:
        raise RuntimeError(f"pillar reference: solve_bvp failed at T = {gel.T} K, pH {gel.pH}: {sol.message}")
    return sol


def _march(constants, mixing, pH, lam0, ratio, guess, T_from, T_to, tol, depth: int = 0):
    """BVP at T_to from the solution at T_from; halves the temperature step on failure
    (the guess must stay close where the response is steep). Returns (sol, guess, T_to)."""
    try:
        sol = _solve_one(Gel1D(constants, mixing, T_to, pH), lam0, ratio, guess, tol)
    except RuntimeError:
        if depth >= 12:
            raise
        mid = 0.5 * (T_from + T_to)
        _, guess, _ = _march(constants, mixing, pH, lam0, ratio, guess, T_from, mid, tol, depth + 1)
        sol = _solve_one(Gel1D(constants, mixing, T_to, pH), lam0, ratio, guess, tol)
    return sol, (sol.x, sol.y), T_to


def pillar_reference(temperatures, pH: float, *, constants: GelConstants = GelConstants(),
                     mixing: str = "truncated", T0: float = 290.0, radius_ratio: float = 2.0,
                     tol: float = 1e-9) -> PillarReferenceResult:
    """Outer radius and pillar hoop stress of the bonded shell at each temperature [K].

    temperatures are visited in the order given (a ramp from T0); radius_ratio = R_o/R_i.
    Where d2W/dlam_r^2 <= 0 somewhere in the shell (the gel's mixing energy is non-convex in
    the radial stretch, NUMERICS.md 2) the smooth radial equilibrium no longer exists: the
    result then stops at the last elliptic temperature and says so (lost_ellipticity_K,
    message) instead of returning a non-solution. Any other BVP failure raises RuntimeError.
    """
    temps = np.atleast_1d(np.asarray(temperatures, dtype=float))
    lam0 = free_stretch(constants, mixing, T0, pH)
    s = np.linspace(1.0, radius_ratio, 41)
    guess = (s, np.vstack([s, np.ones_like(s)]))
    outer, hoop, sols = [], [], []
    T_prev = T0
    for T in temps:
        try:
            sol, guess, T_prev = _march(constants, mixing, pH, lam0, radius_ratio, guess, T_prev, T, tol)
        except RuntimeError as err:
            if "lost ellipticity" not in str(err):
                raise
            n = len(outer)
            return PillarReferenceResult(temps[:n], np.asarray(outer), np.asarray(hoop), sols, lam0, float(T),
                                         f"radial problem not elliptic at T = {T:g} K: {err}")
        gel = Gel1D(constants, mixing, T, pH)
        sols.append(sol)
        y_o = sol.sol(radius_ratio)
        y_i = sol.sol(1.0)
        outer.append(y_o[0] / radius_ratio)
        lam_i = np.array([lam0 * y_i[1], lam0 * y_i[0], lam0])
        hoop.append(gel.cauchy(lam_i)[1])
    return PillarReferenceResult(temps, np.asarray(outer), np.asarray(hoop), sols, lam0, None, "all temperatures solved")
