"""Independent plain numpy/scipy implementation of MODEL.md's free swelling, for the tests.

It shares no code with twistopt: its own Donnan root (scipy brentq on r, in number densities
per m^3, the spec's form), its own energy, its own hand-derived dT/dlam (implicit dr/dJ
by hand), extrema by brentq on that derivative, the equal-energy point by brentq on the
energy difference. It also offers mixing="hong" (chi in Hong's -chi/J place), which the
package deliberately does not implement.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq

K_B = 1.380649e-23
N_A = 6.02214076e23
DEFAULTS = dict(Nv=0.01, v=1e-28, A0=-12.947, B0=0.04496, A1=17.92, B1=-0.0569,
                f=0.05, pKa=4.3, c_salt=1e-3)
_TIGHT = dict(xtol=1e-300, rtol=4 * np.finfo(float).eps, maxiter=500)


class Ref:
    """Free swelling of one gel at one pH, all in plain floats."""

    def __init__(self, pH, mixing, **params):
        kw = dict(DEFAULTS, **params)
        self.__dict__.update(kw)
        self.pH, self.mixing = float(pH), mixing
        self.cH0 = 10.0 ** (-pH)  # mol/L
        self.Ka = 10.0 ** (-self.pKa)
        self.n0 = (self.c_salt + self.cH0) * 1000.0 * N_A  # co-ions per m^3 in the bath
        # lower end of the domain: where dg/dT = b(phi) changes sign (brentq, not closed form)
        bphi = lambda phi: self._b_of_phi(phi)  # noqa: E731
        phis = np.linspace(0.05, 1.0, 2000)
        vals = np.array([bphi(x) for x in phis])
        bad = np.nonzero(vals <= 0)[0]
        if bad.size:
            i = bad[0]
            phi_b = brentq(bphi, phis[i - 1], phis[i], **_TIGHT)
            self.lam_lo = phi_b ** (-1.0 / 3.0) * (1 + 1e-9)
        else:
            self.lam_lo = 1.0 + 1e-9

    # --- Donnan, in number densities (spec form) ---
    def _donnan_F(self, r, J):
        acid = self.f / (self.v * J) * self.Ka / (self.Ka + r * self.cH0)
        return self.n0 * (r - 1.0 / r) - acid

    def donnan(self, J):
        hi = 2.0
        while self._donnan_F(hi, J) < 0:
            hi *= 2.0
        if self._donnan_F(1.0, J) >= 0:
            return 1.0
        return brentq(self._donnan_F, 1.0, hi, args=(J,), **_TIGHT)

    def dr_dJ(self, J):
        r = self.donnan(J)
        den = self.Ka + r * self.cH0
        dF_dr = self.n0 * (1 + 1 / r**2) + self.f / (self.v * J) * self.Ka * self.cH0 / den**2
        dF_dJ = self.f / (self.v * J**2) * self.Ka / den
        return -dF_dJ / dF_dr

    def ion(self, J):
        """v Pi_ion / kT."""
        r = self.donnan(J)
        return self.v * self.n0 * (r + 1 / r - 2)

    def G(self, J):
        r = self.donnan(J)
        cH = r * self.cH0
        alpha = self.Ka / (self.Ka + cH)
        to_n = 1000.0 * N_A
        inside = (cH + r * self.c_salt) * to_n + self.n0 / r
        bath = (self.cH0 + self.c_salt) * to_n + self.n0
        return self.f * math.log(1 - alpha) - J * self.v * inside + (J - 1) * self.v * bath

    # --- mixing: mu = mu_a + T mu_b ---
    def _chi01(self, T):
        return self.A0 + self.B0 * T, self.A1 + self.B1 * T

    def mu(self, phi, T):
        c0, c1 = self._chi01(T)
        if self.mixing == "exact":
            return math.log(1 - phi) + phi + (c0 - c1) * phi**2 + 2 * c1 * phi**3
        if self.mixing == "truncated":
            return (c0 - c1 - 0.5) * phi**2 + (2 * c1 - 1 / 3) * phi**3 - phi**4
        if self.mixing == "hong":
            return math.log(1 - phi) + phi + c0 * phi**2 + 2 * c1 * phi**3
        raise ValueError(self.mixing)

    def dmu_dphi(self, phi, T):
        c0, c1 = self._chi01(T)
        if self.mixing == "exact":
            return -1 / (1 - phi) + 1 + 2 * (c0 - c1) * phi + 6 * c1 * phi**2
        if self.mixing == "truncated":
            return 2 * (c0 - c1 - 0.5) * phi + 3 * (2 * c1 - 1 / 3) * phi**2 - 4 * phi**3
        return -1 / (1 - phi) + 1 + 2 * c0 * phi + 6 * c1 * phi**2

    def _b_of_phi(self, phi):
        if self.mixing == "hong":
            return self.B0 * phi**2 + 2 * self.B1 * phi**3
        return (self.B0 - self.B1) * phi**2 + 2 * self.B1 * phi**3

    def _db_dphi(self, phi):
        if self.mixing == "hong":
            return 2 * self.B0 * phi + 6 * self.B1 * phi**2
        return 2 * (self.B0 - self.B1) * phi + 6 * self.B1 * phi**2

    # --- free swelling ---
    def g(self, lam, T):
        return self.Nv * (1 / lam - 1 / lam**3) + self.mu(lam**-3, T) - self.ion(lam**3)

    def T_of(self, lam):
        phi = lam**-3
        a = self.Nv * (1 / lam - 1 / lam**3) + self.mu(phi, 0.0) - self.ion(lam**3)
        return -a / self._b_of_phi(phi)

    def dT_of(self, lam):
        phi, J = lam**-3, lam**3
        a = self.Nv * (1 / lam - 1 / lam**3) + self.mu(phi, 0.0) - self.ion(J)
        b = self._b_of_phi(phi)
        dphi = -3 * lam**-4
        r = self.donnan(J)
        dion = self.v * self.n0 * (1 - 1 / r**2) * self.dr_dJ(J) * 3 * lam**2
        da = self.Nv * (-1 / lam**2 + 3 / lam**4) + self.dmu_dphi(phi, 0.0) * dphi - dion
        db = self._db_dphi(phi) * dphi
        return -(da * b - a * db) / b**2

    def energy(self, lam, T):
        """W(lam I) / (kT/v) per dry volume."""
        J = lam**3
        c0, c1 = self._chi01(T)
        chi = c0 + c1 / J
        el = 0.5 * self.Nv * (3 * lam**2 - 3 - 6 * math.log(lam))
        if self.mixing == "exact":
            mix = (J - 1) * math.log(1 - 1 / J) + chi * (J - 1) / J
        else:
            mix = (J - 1) * (chi / J - 1 / J - 1 / (2 * J**2) - 1 / (3 * J**3))
        return el + mix + self.G(J)

    def grid(self, n=2000, lam_hi=30.0):
        return np.exp(np.linspace(math.log(self.lam_lo), math.log(lam_hi), n))

    def extrema(self):
        """[(lam, T, +1 max / -1 min)] of T(lam), by brentq on the analytic dT/dlam."""
        lam = self.grid()
        d = np.array([self.dT_of(x) for x in lam])
        out = []
        for i in np.nonzero(np.sign(d[:-1]) != np.sign(d[1:]))[0]:
            x = brentq(self.dT_of, lam[i], lam[i + 1], **_TIGHT)
            out.append((x, self.T_of(x), 1 if d[i] > 0 else -1))
        return out

    def roots(self, T):
        """All stable roots of g(., T) (g rising through 0), ascending."""
        lam = self.grid(2000)
        gv = np.array([self.g(x, T) for x in lam])
        idx = np.nonzero((gv[:-1] < 0) & (gv[1:] >= 0))[0]
        return [brentq(self.g, lam[i], lam[i + 1], args=(T,), **_TIGHT) for i in idx]

    def stretch(self, T, branch="heating"):
        r = self.roots(T)
        return r[-1] if branch == "heating" else r[0]

    def transitions(self):
        ext = self.extrema()
        maxima = [e for e in ext if e[2] == 1]
        minima = [e for e in ext if e[2] == -1]
        if maxima and minima:
            lam_h, T_h, _ = max(maxima)
            lam_c, T_c, _ = min(minima)

            def dW(T):
                s = brentq(self.g, lam_h, 30.0, args=(T,), **_TIGHT)
                c = brentq(self.g, self.lam_lo, lam_c, args=(T,), **_TIGHT)
                return self.energy(s, T) - self.energy(c, T)

            T_eq = brentq(dW, T_c + 1e-9, T_h - 1e-9, **_TIGHT)
            return dict(kind="discontinuous", heating_jump_K=T_h, cooling_jump_K=T_c,
                        equal_energy_K=T_eq, lam_heating_jump=lam_h, lam_cooling_jump=lam_c)
        lam = self.grid()
        d = np.array([self.dT_of(x) for x in lam])
        i = int(np.argmax(d))
        h = 1e-5

        def d2(x):
            return (self.dT_of(x * (1 + h)) - self.dT_of(x * (1 - h))) / (2 * h * x)

        x = brentq(d2, lam[i - 1], lam[i + 1], **_TIGHT)
        return dict(kind="continuous", steepest_K=self.T_of(x), lam_steepest=x)
