# A dimensionless case given directly by the coefficients of eq. (12)-(14).
model: dimensionless
name: dimensionless literature example
damping_ratio: 0.05                                   # zeta
load: 0.1                                             # T_m bar, eq. (11)
stiffness: {cos: [-0.2, -0.1, -0.05], sin: []}        # K_m bar = 1 + sum a_j cos(j W tau) + b_j sin(j W tau)
transmission_error: {cos: [0.01, 0.004, 0.002], sin: []}  # e bar = sum c_j cos + d_j sin, units of b
