# Calibration targets: Table 2 of Molaie et al. (the reference paper), forward motion
# (drive flank loaded), T_m = 4754 lb in. Every number of the table.
#
# The paper's "Forward simulation" is a sweep up in W (direction: up), its "Backward
# simulation" a sweep down (direction: down). "starting point" / "ending point" are in sweep
# order (a down sweep starts at the higher W), as in gear-dyn's events.csv. dte_min /
# dte_max are min and max of lambda bar over the recorded periods at that frequency.
#
# Correction: the table prints 3.362 for the start of band C sweeping down; its own D row
# (sweeping up, band D ends at W = 0.3362 with the same min 0.9994 and max 1.5728) shows
# that this is 0.3362. The table's "No separation" for D sweeping down is kept as a note
# only: sweeping down, band C (0.3362 -> 0.2949) covers D's range.
format: gear_dyn_ros.targets/1
name: paper_table2_forward
source: Molaie et al., Table 2 (properties of starting and ending points of separation and
  backside contact for the forward motion)
flank: forward
omega: [0.2, 3.5, 0.002]
# contact_rule exclusive: the paper classifies each frequency by its minimum lambda bar
# (section 3.1: separation while it stays in -1 .. 1, backside contact once it passes -1),
# so a separation band ends where backside contact begins (A ends at 0.5072, A' starts at
# 0.5062). extra_bands penalize: the table lists every band the paper found.
contact_rule: exclusive
extra_bands: penalize
# Section 3.2 (Fig. 25, forward motion): "the first harmonic [of the mesh stiffness] ...
# about 5 time higher than the second harmonic's values and values are insignificant from
# harmonic number 6th". As soft priors on the candidate's relative stiffness harmonics:
# ln(A1 / (5 A2)) / 0.3 (a factor 1.35 is one sigma) and sqrt(sum_{j>=6} A_j^2) / 0.005.
priors:
  - {kind: harmonic_ratio, series: stiffness, harmonics: [1, 2], ratio: 5.0, sigma: 0.3}
  - {kind: small_harmonics, series: stiffness, from: 6, sigma: 0.005}
features:
  - {kind: band, contact: separation, direction: down, label: A,
     start: {omega: 2.1043, dte_min: 0.9967, dte_max: 1.5879},
     end: {omega: 0.5072, dte_min: -0.9887, dte_max: 2.0266}}
  - {kind: band, contact: separation, direction: up, label: A,
     start: {omega: 1.8911, dte_min: 0.9017, dte_max: 1.6379},
     end: {omega: 2.1062, dte_min: 0.9996, dte_max: 1.5871}}
  - {kind: band, contact: separation, direction: down, label: B,
     start: {omega: 0.4716, dte_min: 0.8851, dte_max: 1.6877},
     end: {omega: 0.3516, dte_min: 0.3153, dte_max: 1.8971}}
  - {kind: band, contact: separation, direction: up, label: B,
     start: {omega: 0.8490, dte_min: 0.7031, dte_max: 1.6216},
     end: {omega: 1.1516, dte_min: 0.9700, dte_max: 1.5149}}
  - {kind: band, contact: separation, direction: down, label: C,
     start: {omega: 0.3362, dte_min: 0.9994, dte_max: 1.5728},
     end: {omega: 0.2949, dte_min: 0.7605, dte_max: 1.7164},
     note: "printed 3.362 in the paper; 0.3362 by its own D row"}
  - {kind: band, contact: separation, direction: up, label: C,
     start: {omega: 0.4851, dte_min: 0.9384, dte_max: 1.6438},
     end: {omega: 0.5120, dte_min: 0.9945, dte_max: 1.5834}}
  - {kind: band, contact: separation, direction: up, label: D,
     start: {omega: 0.3266, dte_min: 0.9487, dte_max: 1.6081},
     end: {omega: 0.3362, dte_min: 0.9994, dte_max: 1.5728}}
  - {kind: band, contact: backside, direction: down, label: "A'",
     start: {omega: 0.5062, dte_min: -1.3628, dte_max: 2.4443},
     end: {omega: 0.4726, dte_min: -1.0129, dte_max: 2.3311}}
  - {kind: no_band, contact: backside, direction: up, label: "A'",
     note: "No backside contact sweeping up"}
