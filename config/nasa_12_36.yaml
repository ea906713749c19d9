# NASA 12/36 spiral bevel gear pair (NASA Glenn Spiral Bevel Gear Test Facility), as in
# Molaie, Samani, Zippo, Pellicano, "Spiral Bevel Gears: nonlinear dynamic model based on
# accurate static stiffness evaluation", Appendix A (Tables 4 and 5) and section 3.1.
# SI units throughout.  "PAPER" marks a number taken or derived from the paper;
# "ESTIMATE" marks a number the paper does not give, with how it was obtained.  The
# estimates are placeholders for a computed static mesh stiffness (LTCA/FEM import or the
# geometry-based estimate) and must not be read as the paper's data.
model: physical
name: NASA 12/36 spiral bevel (Appendix A; stiffness and TE estimated)

pinion:
  teeth: 12                    # PAPER Table 5
  # PAPER Table 5: outer pitch radius 12 / 5.141 / 2 = 1.16709 in (diametral pitch 5.141,
  # Table 4), scaled to mid face by the mean / outer cone distance (3.691 - 0.5) / 3.691:
  pitch_radius: 0.0256283      # m (1.00902 in)
  # ESTIMATE: solid steel cylinder of the outer pitch radius and the face width 1.0 in,
  # density 7850 kg/m^3: 0.5 m r^2 with m = 0.5505 kg.  No shaft or hub included.
  inertia: 2.4186e-4           # kg m^2
gear:
  teeth: 36                    # PAPER Table 5
  # PAPER: 36 / 5.141 / 2 = 3.50126 in outer, x 3.191 / 3.691 to mid face
  pitch_radius: 0.0768850      # m (3.02697 in)
  # ESTIMATE: solid steel disc of the outer pitch radius, 1.0 in thick (m = 4.954 kg).
  inertia: 1.95911e-2          # kg m^2

# ESTIMATE: not listed in the paper; 22.5 deg is the pressure angle usually quoted for
# this NASA test pair (the gear cutter blade angle of Table 5 is 22 deg).
normal_pressure_angle: 22.5    # deg
spiral_angle: 35.0             # deg, PAPER Table 5
# The lever arms r_p, r_g of eq. (10) default to a * pitch radius, a = cos(alpha) cos(beta)
# = 0.756798.  (Table 5's "diameter of cylinder at the base of the tooth", 1.138 in and
# 61.5 in, cannot be base-circle diameters of a 7.0 in gear and is not used.)

# PAPER section 3.2 studies b = 0.01 ... 0.04 in; the main study's value is not stated.
# ESTIMATE: b = 0.01 in (the smallest, the one with backside contact), so the total
# backlash along the line of action is 2b = 0.02 in.
backlash: 5.08e-4              # m
damping_ratio: 0.01            # PAPER Table 4 (ref. [38]); section 3.3 also uses 0.03, 0.05
pinion_torque: 537.12          # N m, PAPER section 3.1 (4754 lb in, 50 % of nominal)
pinion_speed: 100.0            # rpm, PAPER Table 4 (the dynamic study sweeps W instead)
mesh_damping: always           # PAPER eq. (9): C_m (lambda' - e') acts in every state
backside_stiffness: same       # PAPER eq. (12): one K_m for both contact sides

flanks:
  forward:
    # ESTIMATE of the mean mesh stiffness along the line of action: ISO 10300-1 method B
    # mesh stiffness c_gamma = 20 N/(mm um) times the effective face width 0.85 x 25.4 mm
    # = 4.318e8 N/m.  Harmonics: shape only, following what the paper states of its FEM
    # result (section 3.2): first harmonic about 5 x the second, negligible from the 6th,
    # contact ratio between 1 and 2 (Fig. 11); amplitude of the first set to 10 % of k0.
    stiffness:
      mean: 4.318e8                                      # N/m
      cos: [-4.318e7, -8.636e6, -3.454e6, -1.727e6, -8.64e5]
      sin: [-8.636e6, 2.159e6]
    # ESTIMATE of the geometric (unloaded) TE along the line of action: a parabolic TE
    # curve per mesh cycle, as face-milled mismatched flanks give (Fig. 14, 20), of about
    # 40 urad gear rotation peak to peak; its cosine series falls as 1/j^2.
    transmission_error:
      cos: [1.2e-6, -3.0e-7, 1.33e-7, -7.5e-8, 4.8e-8]   # m
      sin: []
  reverse:
    # ESTIMATE: the reverse (coast) flank loaded.  The paper's reverse-motion results
    # (Table 3: larger lambda bar at the same torque) point to a softer mesh; taken as
    # 0.85 x the forward mean with a larger first harmonic (12 %) and its own phase.
    stiffness:
      mean: 3.670e8                                      # N/m
      cos: [-4.404e7, -8.81e6, -3.52e6, -1.76e6, -8.8e5]
      sin: [1.101e7, -2.20e6]
    transmission_error:
      cos: [1.6e-6, -4.0e-7, 1.78e-7, -1.0e-7, 6.4e-8]   # m
      sin: [2.0e-7]

notes: >-
  Dimensional data from Appendix A of the reference paper; mesh stiffness, transmission
  error, inertias, pressure angle and backlash are estimates (see the comments of this
  file).  With them: m_eq = 0.5786 kg, omega_n = 27317 rad/s (4348 Hz), static deflection
  64.1 um, T_m bar = 0.2525 on the forward flank.
