"""Applications: the gear-dyn CLI, the paper study, the stiffness commands."""
