"""Static mesh stiffness: LTCA/FEM tables, Fourier fits, estimates from the geometry."""
