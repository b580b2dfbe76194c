# Generic fighter for flight (Goman & Khrabrov 1994, Eqs. 9-14).
#
# Reference geometry and mass properties: the published F-16 data set of
# Stevens & Lewis, "Aircraft Control and Simulation" (S = 300 ft^2,
# b = 30 ft, cbar = 11.32 ft, W = 20,500 lbf, inertias in slug ft^2
# converted to SI).
#
# The aerodynamic tables are SYNTHETIC: plausible for a fighter, not
# measured. They were generated once from these formulas (alpha in rad,
# s = sin alpha, c = cos alpha) and are the model's truth from here on:
#   C_Z1 = -(3.4 s c + 2.6 s|s|)   attached + vortex envelope (x = 1, rising alpha)
#   C_Z2 = -1.95 s (1 - 0.15 c)    separated envelope (x = 0, falling alpha)
#   C_m1 = 0.03 - 0.25 s           C_m2 = -0.02 - 0.45 s
#   C_X0 = -0.035 + 0.45 s c - 0.9 s^2
#   C_l_beta = -0.10 - 0.12 s + 0.25 max(s - 0.5, 0)   (per rad)
#   C_n_beta = 0.18 c - 0.30 s^2                       (per rad)
#   dCl_vor_dx = 0.12 exp(-((alpha_deg - 40)/18)^2)    (Eq. 10 sensitivity)
# x0 is the smooth form 0.5 (1 - tanh(a1 (alpha - alpha*))).
# Rates are normalized as in the paper: q cbar/V, alpha_dot cbar/V, p b/V,
# r b/V, beta_dot b/V. Controls in rad; positive elevator trailing edge
# down, positive aileron rolls right, positive rudder yaws left.
# Elevator power C_mde = -0.9 (C_Zde = -0.6, implied tail arm 1.5 cbar) is
# that of a supermaneuverable fighter: with the F-16's 25 deg stabilator
# travel it lets the JSBSim flight reach alpha ~ 90 deg in a Cobra-like pull
# (aerostate_ros/sim/flight.py); with -0.6 the pull peaked below 80 deg.
name: generic_fighter
model: aircraft
reference:
  area_m2: 27.87
  chord_m: 3.45          # mean aerodynamic chord cbar
  span_m: 9.144
mass:
  mass_kg: 9298.6
  Ixx: 12875.0           # kg m^2
  Iyy: 75674.0
  Izz: 85552.0
  Ixz: 1331.0
flow_state:
  tau1: 12.0             # cbar/V
  tau2: 5.0              # cbar/V
  x0:
    form: smooth
    a1_per_rad: 7.0
    alpha_star_deg: 30.0
blend_a: 0.3             # g(x) = x + a x (x - 1), Eq. 14
roll_vortex:
  K_beta: 0.6            # per rad, Eq. 9
  tau3: 3.0              # cbar/V, Eq. 9
tables:
  alpha_deg: [-10.0, -5.0, 0.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0, 45.0, 50.0, 55.0, 60.0, 70.0, 80.0, 90.0]
  C_Z1: [0.6598, 0.3150, -0.0000, -0.3150, -0.6598, -1.0242, -1.3969, -1.7667, -2.1222, -2.4529, -2.7484, -3.0000, -3.1999, -3.3421, -3.4222, -3.3886, -3.1030, -2.6000]
  C_Z2: [0.2886, 0.1446, -0.0000, -0.1446, -0.2886, -0.4316, -0.5729, -0.7121, -0.8483, -0.9810, -1.1094, -1.2326, -1.3498, -1.4599, -1.5621, -1.7384, -1.8704, -1.9500]
  C_m1: [0.0734, 0.0518, 0.0300, 0.0082, -0.0134, -0.0347, -0.0555, -0.0757, -0.0950, -0.1134, -0.1307, -0.1468, -0.1615, -0.1748, -0.1865, -0.2049, -0.2162, -0.2200]
  C_m2: [0.0581, 0.0192, -0.0200, -0.0592, -0.0981, -0.1365, -0.1739, -0.2102, -0.2450, -0.2781, -0.3093, -0.3382, -0.3647, -0.3886, -0.4097, -0.4429, -0.4632, -0.4700]
  C_X0: [-0.1391, -0.0809, -0.0350, -0.0028, 0.0148, 0.0172, 0.0043, -0.0234, -0.0651, -0.1197, -0.1853, -0.2600, -0.3416, -0.4275, -0.5151, -0.6851, -0.8309, -0.9350]
  C_l_beta: [-0.0792, -0.0895, -0.1000, -0.1105, -0.1208, -0.1311, -0.1410, -0.1507, -0.1600, -0.1504, -0.1414, -0.1331, -0.1254, -0.1185, -0.1124, -0.1028, -0.0970, -0.0950]
  C_n_beta: [0.1682, 0.1770, 0.1800, 0.1770, 0.1682, 0.1538, 0.1341, 0.1096, 0.0809, 0.0488, 0.0139, -0.0227, -0.0603, -0.0981, -0.1350, -0.2033, -0.2597, -0.3000]
  dCl_vor_dx: [0.0001, 0.0002, 0.0009, 0.0027, 0.0075, 0.0174, 0.0349, 0.0599, 0.0881, 0.1111, 0.1200, 0.1111, 0.0881, 0.0599, 0.0349, 0.0075, 0.0009, 0.0001]
derivatives:
  C_Xq: 0.0
  C_Xde: -0.05
  C_Ybeta: -1.0
  C_Yp: 0.0
  C_Yr: 0.3
  C_Yda: 0.0
  C_Ydr: 0.15
  C_Zq: -4.0
  C_Zalpha_dot: -1.5
  C_Zde: -0.6
  C_lp: -0.2
  C_lr: 0.05
  C_lbeta_dot: 0.0
  C_lda: 0.08
  C_ldr: 0.01
  C_mq: -2.5
  C_malpha_dot: -1.0
  C_mde: -0.9
  C_np: -0.02
  C_nr: -0.2
  C_nda: 0.0
  C_ndr: -0.05
