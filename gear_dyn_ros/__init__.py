"""gear_dyn_ros: nonlinear torsional dynamics of a spiral bevel gear pair with backlash."""

__version__ = '0.1.0'
