"""
Identification of the flow-state model's parameters from data.

* :mod:`.forced_oscillation`: τ1 and K(α) from forced-oscillation derivative
  tables (Goman & Khrabrov 1994, Eqs. 8 and 12), as the paper does for Figs. 4–5.
* :mod:`.output_error`: τ1, τ2, x0(α), blend_a, K_β, τ3 from recorded maneuvers
  by output-error least squares.
* :mod:`.statistics`: standard errors, correlations and identifiability
  warnings from the Jacobian at the optimum, shared by both.
"""
