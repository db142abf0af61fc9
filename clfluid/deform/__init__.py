"""The paper's method: centre lines, slice-wise MLS deformation, blending."""
