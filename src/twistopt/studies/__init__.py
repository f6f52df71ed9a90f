"""Reproducing the paper: verification problems, calibration, the six studies, the report.

- `runner`: study configs (configs/studies/*.toml) -> cases -> full 3-D ramps -> files.
- `pillar`, `pillar_reference`: the gel shell on a rigid pillar (FE slice; independent 1-D BVP).
- `verify`: verification runs with CSV and plots (free-swelling block, pillar shell).
- `calibration`: mu_e/NkT against the paper's 4.837 rad.
- `report`: docs/reproduction.md from the files on disk.
Nothing is imported here, so importing the package does no work.
"""
