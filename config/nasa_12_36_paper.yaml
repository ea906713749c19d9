# NASA 12/36 spiral bevel gear pair CALIBRATED TO THE PAPER'S DYNAMIC RESULTS.
#
# Not a physical estimate: the forward flank's first two stiffness and TE harmonics and the
# backlash (hence T_m bar = delta_s / b and e bar) were fitted by `gear-dyn calibrate` to
# Table 2 of Molaie et al. (config/targets/paper_table2.yaml, forward motion); the reverse
# flank's mean stiffness (hence T_m bar) and first two stiffness and TE harmonics to Table 3
# (paper_table3.yaml, reverse motion).  Everything else is nasa_12_36 (the Appendix A data and
# the geometry estimate, see config/nasa_12_36.yaml).  The fit does NOT reach the issue's
# tolerance (0.01 in W, 0.1 in lambda bar) on every band: see `notes` and the calibration
# reports.  Agreement with Tables 2-3 is by construction and is no validation; the other
# findings of the paper (Fig. 24, backlash and damping studies) are the checks
# (`gear-dyn study paper`).  Reproduce: the commands in `sources.calibration.commands`.
model: physical
name: NASA 12/36 spiral bevel, calibrated to the paper's Tables 2-3 (dynamic results)

pinion:
  teeth: 12
  pitch_radius: 0.0256283      # m
  inertia: 2.4186e-4           # kg m^2 (estimate, as nasa_12_36)
gear:
  teeth: 36
  pitch_radius: 0.0768850      # m
  inertia: 1.95911e-2          # kg m^2 (estimate, as nasa_12_36)
normal_pressure_angle: 20.3    # deg (estimate, as nasa_12_36)
spiral_angle: 35.0             # deg, PAPER Table 5
# CALIBRATED (Table 2): total normal backlash 2b.  nasa_12_36 has 5.08e-4.
backlash: 0.000597117188              # m
damping_ratio: 0.01            # PAPER Table 4
pinion_torque: 537.12          # N m, PAPER section 3.1
pinion_speed: 100.0            # rpm
mesh_damping: always
backside_stiffness: same

flanks:
  forward:
    stiffness:
      mean: 406490000                                      # N/m (estimate)
      # CALIBRATED: cos 1 and cos 2 (Table 2); the rest the estimate
      cos: [124703450.6, 5039054.783, 863560, 69985, 317450, -47010]   # N/m
      sin: [-640870, 3556200, 880680, -122520, 1253600, 251580]
    transmission_error:
      # CALIBRATED: cos 1 and cos 2 (Table 2); the rest the estimate
      cos: [1.760434791e-06, 4.709705067e-06, 1.3694e-07, 5.2148e-08, 1.5017e-08, -3.0628e-09, -1.1971e-08]   # m
      sin: [4.8379e-07, 2.3293e-07, 1.4562e-07, 9.9529e-08, 7.026e-08, 4.9744e-08, 3.4551e-08]
  reverse:
    # REVERSE FLANK CALIBRATED TO TABLE 3
    stiffness:
      mean: 206733424.7                                      # N/m
      cos: [23735708.92, 230607.9744, 1365006.591, 1202362.863, 88165.08984]   # N/m
      sin: [-7289313.485, 2989624.591, 196364.1029, -367867.7299, 787866.959]
    transmission_error:
      cos: [1.265228257e-06, 4.644352815e-06, 2.184819077e-07, 1.188271581e-07, 7.274192085e-08, 4.774083629e-08, 3.270082936e-08]   # m
      sin: [2.006506883e-07, 9.99010007e-08, 6.613381606e-08, 4.911060814e-08, 3.87878492e-08, 3.181696373e-08, 2.676112045e-08]
notes: >-
  Calibrated to the paper's dynamic results, not a physical estimate: forward flank (cos 1, cos 2 of stiffness and TE) and backlash fitted by gear-dyn calibrate to Table 2 (720 evaluations, cost 171.1, 23 of 51 residual rows within tolerance); reverse flank (mean, cos 1, cos 2 of stiffness, cos 1, cos 2 of TE) fitted to Table 3 (600 evaluations, cost 69.12, 22 of 38 rows within tolerance). Fitted with sweeps on the grid W = 0.27-2.3 step 0.02, refined to 0.004 within 0.03 of every target edge, 200 transient + 30 recorded mesh periods per frequency; band edges found with another grid or window differ somewhat (the branches coexist, so where a sweep jumps depends on its steps). Not every band edge is within 0.01 in W nor every lambda bar within 0.1 (see the calibration report). Inertias, pressure angle, mean forward stiffness and the other harmonics are the estimates of nasa_12_36.
sources:
  calibration:
    targets: [paper_table2, paper_table3]
    commands:
      - "gear-dyn calibrate nasa_12_36 config/targets/paper_table2.yaml --out calib_table2 --omega 0.27 2.3 0.02 --refine 0.004 --vary backlash=3.6e-4:6.0e-4 --vary flanks.forward.stiffness.cos.0=2e7:1.3e8 --vary flanks.forward.stiffness.cos.1=0:3e7 --vary flanks.forward.transmission_error.cos.0=0:1.2e-5 --vary flanks.forward.transmission_error.cos.1=0:6e-6 --budget 720 --popsize 6 --tol 0.01 --seed 1 --scheduler dask --transient 200 --record 30 --workers 2"
      - "gear-dyn calibrate calib_table2/gear_pair.yaml config/targets/paper_table3.yaml --out calib_table3 --omega 0.27 2.3 0.02 --refine 0.004 --vary flanks.reverse.stiffness.mean=1.3e8:4.2e8 --vary flanks.reverse.stiffness.cos.0=5e6:6e7 --vary flanks.reverse.stiffness.cos.1=0:2e7 --vary flanks.reverse.transmission_error.cos.0=0:1.2e-5 --vary flanks.reverse.transmission_error.cos.1=0:6e-6 --budget 600 --popsize 6 --tol 0.01 --seed 1 --scheduler dask --transient 200 --record 30 --workers 2"
