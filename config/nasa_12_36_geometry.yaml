# Geometry of the NASA 12/36 spiral bevel pair for `gear-dyn stiffness estimate`, from
# Appendix A of the reference paper (Tables 4, 5); SI units, angles in degrees.
model: bevel_geometry
name: NASA 12/36 spiral bevel (Appendix A)
pinion:
  teeth: 12
  addendum_angle: 3.88367        # face angle 22.31667 - pitch angle 18.433
  dedendum_angle: 1.56640        # pitch angle 18.433 - root angle 16.8666
  # Table 5: transverse circular thickness at the pitch cone 0.32 in of a 0.6111 in pitch
  # (pi / 5.141): 1.047 x half the pitch.
  thickness_factor: 1.047
gear:
  teeth: 36
  addendum_angle: 0.93340        # 72.5 - 71.5666
  dedendum_angle: 3.88327        # 71.5666 - 67.68333
  # Table 5 gives 0.15 in, which with the pinion's 0.32 in would leave 0.14 in of
  # backlash: not credible (a misprint). ESTIMATE: the rest of the pitch, 2 - 1.047.
  thickness_factor: 0.953
shaft_angle: 90.0
outer_cone_distance: 0.0937514   # 3.691 in
face_width: 0.0254               # 1.0 in
mean_spiral_angle: 35.0
# ESTIMATE: the forward (drive) flanks are the pinion concave and gear convex sides; their
# cutter blade angles (Table 5) are 18.6 and 22.0 deg: mean 20.3 deg.
normal_pressure_angle: 20.3
young_modulus: 2.0684e11         # 30e6 psi
poisson_ratio: 0.3
pinion_torque: 537.12            # N m, section 3.1
backlash: 5.08e-4                # m, as the dynamic preset (2b = 0.02 in), thins both teeth
# ESTIMATE of the ease-off (mismatch) of a face-milled, ground pair: parabolic crowning.
# The profile crowning is sized so that the first stiffness harmonic is about 5 times the
# second, as section 3.2 states of the FEM result (15 um gives 4.8; 6 um would give 3.7);
# the unloaded TE is then a few micrometres, the order Fig. 14 suggests.
ease_off:
  profile_crowning: 15.0e-6
  lengthwise_crowning: 12.0e-6
  bias: 0.0
# The reverse (coast) flanks: pinion convex / gear concave, blade angles 24.9 and 22.0 deg.
reverse:
  normal_pressure_angle: 23.45
  ease_off:
    profile_crowning: 15.0e-6
    lengthwise_crowning: 12.0e-6
    bias: 0.0
