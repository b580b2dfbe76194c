# NACA 0015 airfoil with trailing-edge separation (Goman & Khrabrov 1994, Eqs. 2-4, Fig. 2).
#
# tau1, tau2: the paper's least-squares fit to the ramp data of its Fig. 2,
# tau1 ~ 0.52 c/V, tau2 ~ 4.5 c/V.
# static_lift: a representative static C_L(alpha) polar of a NACA 0015 at
# moderate Reynolds number (stall near 14-16 deg, gradual trailing-edge
# separation). It is NOT digitized from the paper's figure; it is shaped
# like it. The model inverts it through Eq. 2 to obtain x0(alpha).
name: naca0015
model: airfoil
reference:
  chord_m: 0.55          # tunnel model chord (c in c/V)
tunnel:
  airspeed_mps: 14.0
flow_state:
  tau1: 0.52             # c/V
  tau2: 4.5              # c/V
  x0:
    form: static_lift
    alpha_deg: [0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0, 14.0, 16.0, 18.0, 20.0, 22.0, 24.0, 26.0, 28.0, 30.0]
    C_L:       [0.0, 0.219, 0.438, 0.655, 0.862, 1.030, 1.140, 1.185, 1.150, 1.050, 0.950, 0.880, 0.840, 0.820, 0.815, 0.820]
