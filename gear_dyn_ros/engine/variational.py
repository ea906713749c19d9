"""
The variational equation: the state together with its n x n Jacobian, over whole steps.

In branch k the family is x' = A_k(phi) x + b_k(phi), so the Jacobian J = dx/dx0 obeys
J' = A_k(phi) J: the RK4 step that advances the state advances [J | x] as one block
(:func:`gear_dyn_ros.engine.steps.rk4_block`), and a tabulated step map [M | q] gives
J -> M J.  At a crossing the Jacobian jumps by the saltation matrix
(:func:`gear_dyn_ros.engine.events.saltation`): the identity wherever the vector field is
continuous across the threshold (the gear pair with mesh damping in every branch: the
restoring force K (u - s) vanishes at u = s), not the identity where it jumps (the gear
pair with ``mesh_damping: contact``, whose damping force switches off at u = +-1).

The steps, crossings and branch decisions are exactly those of
:func:`gear_dyn_ros.engine.rk4.run_steps` (the state column is computed by the same
arithmetic), so the state after :func:`run_jacobian` equals the state after as many steps
of ``run_steps``.
"""

import numpy as np

from .jit import kernel
from .law import M_N, new_workspace, OK, X_BRANCH, X_INDEX, X_STATE, X_TAU
from .rk4 import macro_step, tabulate


@kernel
def run_jacobian(x, jac, n_steps, maps, grid, built, substeps, w, coef, meta, phase0, acc):
    """
    Advance ``x`` (X_* columns) by ``n_steps`` macro steps and ``jac`` (n x n) with it.

    ``jac`` is multiplied in place by the Jacobian of these steps (start it at the identity
    for dx_end / dx_start).  Returns a status (on a failure ``x`` and ``jac`` hold the
    values before the failing step).
    """
    n = meta[M_N]
    cols = n + 1
    n_grid = maps.shape[1]
    dt = 2.0 * np.pi / (n_grid * w)
    vals, blk = new_workspace(coef, meta, cols)
    y = np.empty((n, cols))
    nxt = np.empty((n, cols))
    for i in range(n):
        for j in range(n):
            y[i, j] = jac[i, j]
        y[i, n] = x[X_STATE + i]
    k = int(x[X_INDEX])
    branch = int(x[X_BRANCH])
    tau0 = x[X_TAU]
    status = OK
    done = 0
    tabulate(maps, grid, built, branch, substeps, phase0, w, coef, meta)
    for step in range(n_steps):
        phase = phase0 + 2.0 * np.pi * k / n_grid
        branch_end, status = macro_step(y, nxt, cols, maps, grid, k, branch, dt, substeps,
                                        phase, w, coef, meta, vals, blk, acc, False)
        if status != OK:
            break
        for i in range(n):
            for j in range(cols):
                y[i, j] = nxt[i, j]
        if branch_end != branch:
            tabulate(maps, grid, built, branch_end, substeps, phase0, w, coef, meta)
        branch = branch_end
        k = 0 if k + 1 == n_grid else k + 1
        done = step + 1
    x[X_TAU] = tau0 + done * dt
    for i in range(n):
        for j in range(n):
            jac[i, j] = y[i, j]
        x[X_STATE + i] = y[i, n]
    x[X_INDEX] = k
    x[X_BRANCH] = branch
    return status
