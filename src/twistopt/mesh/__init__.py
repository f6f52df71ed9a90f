"""Meshes: static topology plus differentiable coordinates.

- `blocks`: structured multi-block quad machinery (weights over control points).
- `actuator`: the pinwheel actuator's section (quad) and rod (hex8) meshes.
- `export`: meshio VTU / XDMF writers and the Hencky strain of a field.
"""
from twistopt.mesh.actuator import (ActuatorDesign, ActuatorTopology, ELASTOMER, GEL, MeshResolution,
                                    SectionTopology, build_section_topology, build_topology,
                                    control_points, make_design, mesh_resolution, node_coordinates,
                                    section_coordinates, validate_design)

__all__ = ["ActuatorDesign", "ActuatorTopology", "ELASTOMER", "GEL", "MeshResolution", "SectionTopology",
           "build_section_topology", "build_topology", "control_points", "make_design",
           "mesh_resolution", "node_coordinates", "section_coordinates", "validate_design"]
