"""The helical rod's energy written out independently of the reduced model's kernels, for the
tests: F~ = [p_X, p_Y, K x p + v] with K = (k_x, k_y, tau), v = (v_x, v_y, lam), built with
jnp.cross at the Gauss points and summed with the materials' element energies."""
import jax
import jax.numpy as jnp

from twistopt.models import reduced_section as rs


def helical_energy(am, q):
    """E(u [nn, 3] m, K [3] 1/m, v [3]) [J/m] of a section state of the reduced model `am` for Load q."""
    M, A = am.model, am.model.args
    dNdX, dA = rs.quad_geometry(q.X, A["cells"])
    X3 = jnp.concatenate([q.X, jnp.zeros((q.X.shape[0], 1))], axis=1)
    NG = jnp.asarray(rs._N_GAUSS)

    def energy(u, K, v):
        x3, E = X3 + u, 0.0
        for g in ("gel", "elastomer"):
            ids = A[g]
            e_of_F = rs.element_energy_of_F(M.energies, g == "elastomer")

            def one(x_e, dN, da):
                grad = jnp.einsum("ai,qaj->qij", x_e, dN)
                p = NG @ x_e
                third = jnp.cross(jnp.broadcast_to(K, p.shape), p) + v
                return e_of_F(jnp.concatenate([grad, third[:, :, None]], axis=2), da, q.material)
            E = E + jnp.sum(jax.vmap(one)(x3[A["cells"][ids]], dNdX[ids], dA[ids]))
        return E
    return energy
