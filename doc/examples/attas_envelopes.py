"""
Write the ATTAS envelope table used with the book's quasi-steady stall records.

The attached (x = 1) and separated (x = 0) envelopes of C_Z and C_m against
alpha from the start values of Jategaonkar's chapter04/mDefCase27.m
(Kirchhoff's flow-separation model of the ATTAS): C_L = C_L0 + C_Lalpha
alpha ((1 + sqrt(x))/2)^2, so C_L1 = C_L0 + C_Lalpha alpha and
C_L2 = C_L0 + C_Lalpha alpha / 4; C_D = C_D0 + C_L^2/(e pi A) + C_D_X0 (1 - x);
C_m(25 %) = C_m0 + C_malpha alpha + C_M_X0 (1 - x), moved to the CG
(x_AC - x_CG = -0.02 m); C_Z = -C_L cos alpha - C_D sin alpha. These are
start values of a fit, not identified values::

    python doc/examples/attas_envelopes.py attas_envelopes.csv
"""

import csv
import math
import sys

CD0, EFAK, CL0, CL_ALPHA = 0.05, 1.0, 0.25, 5.0
CM0, CM_ALPHA = 0.22, -1.2
CD_X0, CM_X0 = 0.05, -0.1
ASPECT_RATIO = 7.22
X_AC_CG = -0.02 / 3.159            # reference point of the book's C_m from the CG, in chords


def rows():
    """Yield (alpha_deg, C_Z1, C_Z2, C_m1, C_m2) from -5 to 30 deg."""
    for alpha_deg in range(-5, 31):
        a = math.radians(alpha_deg)
        cz = []
        for CL, extra in ((CL0 + CL_ALPHA * a, 0.0), (CL0 + CL_ALPHA * a / 4.0, CD_X0)):
            CD = CD0 + CL * CL / (EFAK * math.pi * ASPECT_RATIO) + extra
            cz.append(-CL * math.cos(a) - CD * math.sin(a))
        cm1 = CM0 + CM_ALPHA * a - cz[0] * X_AC_CG
        cm2 = CM0 + CM_ALPHA * a + CM_X0 - cz[1] * X_AC_CG
        yield alpha_deg, cz[0], cz[1], cm1, cm2


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print('usage: attas_envelopes.py OUT.csv', file=sys.stderr)
        return 2
    with open(argv[0], 'w', newline='', encoding='utf-8') as f:
        writer = csv.writer(f)
        writer.writerow(['alpha_deg', 'C_Z1', 'C_Z2', 'C_m1', 'C_m2'])
        for row in rows():
            writer.writerow([row[0]] + [f'{v:.5f}' for v in row[1:]])
    return 0


if __name__ == '__main__':
    sys.exit(main())
