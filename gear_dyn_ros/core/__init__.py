"""Core: parameter tables, settings, config loading, the physical-to-dimensionless model."""
