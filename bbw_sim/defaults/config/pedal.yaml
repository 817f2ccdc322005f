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
vibration:                         # the ABS cue of Model 2 (sec. 4.2): a sinusoidal force overlay while ABS is active
  frequency_hz: 15.0               # Hz (our choice; pump and valve pulsation is felt at 10-30 Hz)
  amplitude_n: 25.0                # N, force amplitude at the pad (our choice: clearly felt)
vibration_filter:                  # Model 5: "the vibration at the brake pedal was filtered out" (sec. 4.2)
  cutoff_hz: 2.0                   # Hz, second-order Butterworth low-pass on the vibration overlay: -35 dB at 15 Hz (our choice)
