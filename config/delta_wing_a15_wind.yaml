# Slender delta wing, aspect ratio A = 1.5, in the wind tunnel
# (Goman & Khrabrov 1994, Eqs. 3, 5-6, 9-11, Figs. 3-5).
#
# tau1 = 15 c/V: the paper's fit to the forced pitch and roll oscillation
# derivatives of Figs. 4-5 (the paper cannot explain why it is 10x the water-tunnel value). x0(alpha): as in the water tunnel,
# chord, shaped like the bold curve of Fig. 3 (breakdown crosses the
# trailing edge near 20 deg, reaches the apex near 50 deg); it is not
# digitized. Polhamus constants: k_p = pi*A/2 (default), k_v = pi.
# Attached-flow rate derivatives and the roll block are representative
# values for a 70-deg delta, documented as assumptions.
name: delta_wing_a15_wind
model: delta_wing
reference:
  chord_m: 0.60          # root chord c
  span_m: 0.2250         # lateral length b of pb/V: the paper's semispan, A = 4 b^2 / S
tunnel:
  airspeed_mps: 30.0     # wind tunnel
geometry:
  aspect_ratio: 1.5
attached:
  C_Lq: 1.2              # per qc/V
  C_Lalpha_dot: 0.6      # per alpha_dot c/V
flow_state:
  tau1: 15.0             # c/V
  tau2: 0.5              # c/V
  x0:
    form: table
    alpha_deg: [0.0, 10.0, 18.0, 22.0, 26.0, 30.0, 34.0, 38.0, 42.0, 46.0, 50.0, 60.0, 90.0]
    values:    [1.0, 1.0,  1.0,  0.92, 0.78, 0.62, 0.47, 0.33, 0.21, 0.11, 0.04, 0.0, 0.0]
roll:
  K_beta: 0.8            # dx_l/dbeta = -dx_r/dbeta, per rad
  tau3: 0.5              # c/V
  C_lp: -0.15            # per pb/V, attached flow
  C_lbeta_dot: 0.0
  alpha_deg: [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 90.0]
  dCl_vor_dx: [0.0, 0.03, 0.07, 0.10, 0.11, 0.10, 0.08, 0.0]   # dC_l^vor/dx
  C_l_beta:   [0.0, -0.05, -0.10, -0.12, -0.10, -0.08, -0.06, 0.0]  # per rad
