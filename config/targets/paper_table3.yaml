# Calibration targets: Table 3 of Molaie et al. (the reference paper), reverse motion
# (coast flank loaded), T_m = 4754 lb in. Every number of the table.
#
# Directions and point order as in paper_table2.yaml: "Forward simulation" = sweep up,
# "Backward simulation" = sweep down; start and end in sweep order. The paper finds no
# backside contact in reverse motion.
format: gear_dyn_ros.targets/1
name: paper_table3_reverse
source: Molaie et al., Table 3 (properties of starting and ending points of separation and
  backside contact for the reverse motion)
flank: reverse
omega: [0.2, 3.5, 0.002]
# contact_rule exclusive: the paper classifies each frequency by its minimum lambda bar
# (section 3.1: separation while it stays in -1 .. 1, backside contact once it passes -1),
# so a separation band ends where backside contact begins (A ends at 0.5072, A' starts at
# 0.5062). extra_bands penalize: the table lists every band the paper found.
contact_rule: exclusive
extra_bands: penalize
features:
  - {kind: band, contact: separation, direction: down, label: A,
     start: {omega: 2.0418, dte_min: 0.9993, dte_max: 2.1285},
     end: {omega: 1.3024, dte_min: -0.9943, dte_max: 2.9623}}
  - {kind: band, contact: separation, direction: up, label: A,
     start: {omega: 1.9573, dte_min: 0.8827, dte_max: 2.2207},
     end: {omega: 2.0438, dte_min: 0.9998, dte_max: 2.1279}}
  - {kind: band, contact: separation, direction: down, label: B,
     start: {omega: 1.0795, dte_min: 0.9940, dte_max: 2.0507},
     end: {omega: 0.6551, dte_min: -0.9880, dte_max: 2.8879}}
  - {kind: band, contact: separation, direction: up, label: B,
     start: {omega: 0.9172, dte_min: 0.6418, dte_max: 2.2602},
     end: {omega: 1.0795, dte_min: 0.9940, dte_max: 2.0507}}
  - {kind: band, contact: separation, direction: down, label: C,
     start: {omega: 0.5072, dte_min: 0.9987, dte_max: 2.0575},
     end: {omega: 0.4438, dte_min: 0.5340, dte_max: 2.3478}}
  - {kind: band, contact: separation, direction: up, label: C,
     start: {omega: 0.4927, dte_min: 0.8859, dte_max: 2.1534},
     end: {omega: 0.5072, dte_min: 0.9987, dte_max: 2.0575}}
  - {kind: no_band, contact: backside, direction: up, note: "No backside contact"}
  - {kind: no_band, contact: backside, direction: down, note: "No backside contact"}
