"""bbw-sim: haptic driving simulator for brake-pedal feel in brake-by-wire cars.

Reproduces S. Park, "Effect of brake pedal impedance on braking performance in
EH-BBW system" (Int. J. Automotive Technology, 2005).
"""

__version__ = "0.7.0"
