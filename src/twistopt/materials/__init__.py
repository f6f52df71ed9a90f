"""Material point kernels: pure energy densities of F (and stimuli), stresses by autodiff.

- `gel`: PNIPAM gel of MODEL.md (network, Flory-Huggins mixing, Donnan ions), per dry or
  per free-swollen reference volume.
- `elastomer`: nearly incompressible neo-Hookean strips, isochoric and volumetric parts kept
  apart for mean-dilatation elements.
"""
from twistopt.materials import elastomer, gel

__all__ = ["elastomer", "gel"]
