# Pedal feel: the impedance F(x, dx/dt) that the motor renders at the pad
# (paper sec. 2.1).  x is the pedal stroke (m, 0 at rest, positive pressed),
# dx/dt its rate (m/s).  The feel is defined on 0 <= x <= max_stroke_m; the
# mechanical end stops are the rig's, not the feel's.
max_stroke_m: 0.10                 # m, sec. 2.2: "the maximum stroke we can get at the pedal is around 10 cm"
feels:
  booster:                         # eq. 8, stroke simulator with vacuum booster (sec. 2.1.1); coefficients are our choice
    kind: booster_eq8              # F = -C1/(C2 + C3 x) + C4/(C5 - C3 x) + C6 + C7 x + C8 dx/dt + C9 dx/dt|dx/dt|
    c1: 1.0                        # N*m, vacuum chamber term (A_d m_v R T, scaled)
    c2: 0.05                       # m, V_v0 / A_d
    c3: 1.0                        # -, A_d / A_d (the stroke enters both chamber volumes)
    c4: 0.8                        # N*m, apply chamber term (A_a m_a R T, scaled)
    c5: 0.11                       # m, V_a0 / A_d: the feel stiffens progressively towards the end of travel
    c6: 30.0                       # N, spring preloads minus cylinder friction
    c7: 1500.0                     # N/m, K_cs + K_rs
    c8: 40.0                       # N*s/m, R_p, pipe flow resistance
    c9: 20.0                       # N*s^2/m^2, A_mc^3 / C_q^2 (applied as dx/dt*|dx/dt| so that release is damped too)
  linear:                          # eq. 10, stroke simulator without vacuum booster (sec. 2.1.2)
    kind: linear_eq10
    c1_n_per_m: 2000.0             # N/m, C1 = L (K_m + K_w A_m^2/A_w^2) (our choice: 200 N at full stroke)
    c2_n_s_per_m: 60.0             # N*s/m, C2 = L R_p A_m^2 (our choice)
# The ABS cue of Model 2 (sec. 4.2): the pedal pulsation of a conventional return-pump ABS,
# driven by the ABS pressure cycle of brake.yaml (bbw_sim/models/pedal_feel.py):
#     F_vib = gain_n_s * (-dP/dt) / P_lock   while ABS is active (positive: pushes the pedal back)
# P the wheel pressure, P_lock the pressure that locked the wheel in this cycle.  On a dump the
# outlet valve releases wheel fluid to the low-pressure accumulator and the return pump feeds it
# back into the master-cylinder circuit: the pedal is pushed back; on a rebuild the inlet valve lets
# master-cylinder fluid to the wheel: the pedal sinks (Saab 9-5 WIS "Return pump, ABS function":
# the pump runs while an outlet valve is open and returns the fluid to the master cylinder; BMW TIS
# ASC5 and Mercedes-Benz Bosch ABS hydraulic unit A7/3: low-pressure accumulator and return pump;
# Jeep Grand Cherokee 1996 service information: the pedal pulsations "are caused by the isolating,
# building and decaying of brake fluid pressure").  The pulsation is at the ABS cycle frequency
# (5-15 Hz, brake.yaml) and zero-mean over a cycle (the fluid returned on the dump flows back on
# the rebuild).  No source found gives its force at the pad: the amplitude is our choice.  The
# return pump's own ripple (its piston frequency) is not modelled: no source gives its force at
# the pedal either.
vibration:
  gain_n_s: 1.0                    # N*s, G (our choice): a dump (P falls at P_lock / dump_time_constant_s = 25 P_lock/s
                                   # at its onset) pushes back 25 N, the fast rebuild (rebuild_rate_1_s = 20) lets the
                                   # pedal sink 20 N, the slow ramp 3 N: 45 N peak to peak, well above the force JND
                                   # below at an ABS stop's pedal force (~250 N full stroke: 17 N; the former 25 N sine)
# Model 5: "the vibration at the brake pedal was filtered out" (sec. 4.2), with ABS working normally
vibration_filter:
  cutoff_hz: 1.0                   # Hz, second-order Butterworth low-pass on the pulsation (our choice): -32 dB at
                                   # 6.5 Hz, the slowest ABS cycle of an emergency stop; what passes is the slow drift of
                                   # P_lock from cycle to cycle, a few N, below the force JND
  force_jnd_fraction: 0.07         # -, the Weber fraction for force, ~7% of the reference force (Pang, Tan & Durlach 1991,
                                   # "Manual discrimination of force using active finger motion", Perception &
                                   # Psychophysics 49: the hand; for the foot Abbink & van der Helm 2004, "Force
                                   # perception measurements at the foot", IEEE SMC, found a JND for force sinusoids that
                                   # falls with frequency and depends on footwear).  Not used by the simulation: the
                                   # requirement Model 5's filter meets (what is left of the pulsation stays below this
                                   # fraction of the pedal force) and Model 2's cue exceeds; tests/models/test_pedal_cues.py
