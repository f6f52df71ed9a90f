"""Finite elements: hex8 kernels, element groups, Dirichlet partition, sparse assembly."""
from .dirichlet import DofPartition, gather, scatter
from .groups import FORMULATIONS, ElementGroup
from .hex8 import check_elements, element_geometry
from .sparsity import BlockMap, assemble, build_blocks
from .system import FESystem, build_system

__all__ = ["DofPartition", "gather", "scatter", "FORMULATIONS", "ElementGroup",
           "check_elements", "element_geometry", "BlockMap", "assemble", "build_blocks",
           "FESystem", "build_system"]
