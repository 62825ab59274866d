"""Geometry of the Touch stylus in the pen frame {P} (metres).

{P}: origin at the gimbal centre, the point OpenHaptics reports as the stylus position; +z along
the stylus axis from the tip toward the back end, so the tip lies on −z; +y toward the stylus's
top, where the two buttons sit; +x completes a right-handed frame. With the stylus in the inkwell
{P} is aligned with {D}.

No published source gives the button's position or the stylus radius (see docs/simulation.md):
every value here is "assumed" from photographs and a typical pen grip, and the estimators treat
the fingertip offset as unknown with a weak prior around NOMINAL_FINGERTIP_OFFSET_P.
"""
import numpy as np

# Assumed: stylus radius where the buttons are.
STYLUS_RADIUS_M = 0.006
# Assumed: the button 1 (grey) centre, on the stylus surface, 30 mm toward the tip from the gimbal.
BUTTON_POSITION_P = np.array([0.0, STYLUS_RADIUS_M, -0.030])
# Assumed: where hand tracking puts the index fingertip when the pad rests on the button: the
# tracked joint sits near the nail end (~8 mm above the surface) and a little toward the tip.
NOMINAL_FINGERTIP_OFFSET_P = np.array([0.0, STYLUS_RADIUS_M + 0.008, -0.036])
# Assumed: spread of that offset between users and grips (1σ per axis), used as the prior.
FINGERTIP_OFFSET_PRIOR_STD_M = np.array([0.006, 0.006, 0.012])
