# NASA 12/36 spiral bevel gear pair (NASA Glenn Spiral Bevel Gear Test Facility), as in
# Molaie, Samani, Zippo, Pellicano, "Spiral Bevel Gears: nonlinear dynamic model based on
# accurate static stiffness evaluation", Appendix A (Tables 4 and 5) and section 3.1.
# SI units throughout.  "PAPER" marks a number taken or derived from the paper;
# "ESTIMATE" marks a number the paper does not give, with how it was obtained.  The
# estimates are placeholders for a computed static mesh stiffness (LTCA/FEM import or the
# geometry-based estimate) and must not be read as the paper's data.
model: physical
name: NASA 12/36 spiral bevel (Appendix A; stiffness and TE estimated from the geometry)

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

# ESTIMATE: not listed in the paper.  The forward (drive) flanks are the pinion concave and
# gear convex sides, whose cutter blade angles (Table 5) are 18.6 and 22.0 deg: 20.3 deg.
normal_pressure_angle: 20.3    # deg
spiral_angle: 35.0             # deg, PAPER Table 5
# The lever arms r_p, r_g of eq. (10) default to a * pitch radius, a = cos(alpha) cos(beta)
# = 0.768276.  (Table 5's "diameter of cylinder at the base of the tooth", 1.138 in and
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
  # FROM THE GEOMETRY: `gear-dyn stiffness estimate config/nasa_12_36_geometry.yaml` (ISO
  # 10300-1 virtual gears of Appendix A, potential-energy tooth-pair stiffness, sliced face,
  # estimated ease-off, load balance at 537.12 N m; Fourier series keeping 99.9 % of the AC
  # energy).  The geometry is the paper's; the ease-off and the flank pressure angles are
  # estimates (see that file), so these are estimates too, not the paper's FEM results.
  # Mean stiffness: ISO 10300 Method B gives 4.318e8 N/m for both flanks.
  forward:
    stiffness:
      mean: 4.0649e+08                                      # N/m
      cos: [2.2973e+07, 3.1669e+06, 8.6356e+05, 69985, 3.1745e+05, -47010]   # N/m
      sin: [-6.4087e+05, 3.5562e+06, 8.8068e+05, -1.2252e+05, 1.2536e+06, 2.5158e+05]
    transmission_error:
      cos: [1.7343e-06, 3.8502e-07, 1.3694e-07, 5.2148e-08, 1.5017e-08, -3.0628e-09, -1.1971e-08]   # m
      sin: [4.8379e-07, 2.3293e-07, 1.4562e-07, 9.9529e-08, 7.026e-08, 4.9744e-08, 3.4551e-08]
  reverse:
    stiffness:
      mean: 4.0637e+08                                      # N/m
      cos: [3.2434e+07, 7.1676e+05, 1.5006e+06, 1.3218e+06, 96923]   # N/m
      sin: [-8.0134e+06, 3.2866e+06, 2.1587e+05, -4.0441e+05, 8.6613e+05]
    transmission_error:
      cos: [1.8569e-06, 4.5782e-07, 1.9874e-07, 1.0809e-07, 6.6169e-08, 4.3427e-08, 2.9746e-08]   # m
      sin: [1.8252e-07, 9.0874e-08, 6.0158e-08, 4.4673e-08, 3.5283e-08, 2.8942e-08, 2.4343e-08]

notes: >-
  Dimensional data from Appendix A of the reference paper; mesh stiffness and
  transmission error estimated from the Appendix A geometry by gear-dyn stiffness estimate
  (config/nasa_12_36_geometry.yaml); inertias, pressure angle, ease-off and backlash are
  estimates (see the comments of this file).
