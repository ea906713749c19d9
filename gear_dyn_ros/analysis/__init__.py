"""Analysis of gear-dynamics samples: sweeps, Poincare maps, contact events, spectra."""
