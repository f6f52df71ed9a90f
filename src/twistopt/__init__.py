"""twistopt: differentiable FE design of hydrogel/elastomer twisting actuators.

float64 is enabled here, once, for the whole package: the FE core, the Donnan
root and the implicit gradients all need it.
"""
import jax

jax.config.update("jax_enable_x64", True)

__version__ = "0.1.0"
