# Vehicle: the paper's two-degree-of-freedom single-wheel model (sec. 4.1.1,
# eqs. 11-13, after Tabe et al. 1985), the cruise back to the reference speed
# after the pedal is released (sec. 4.1), the lead car and the road surfaces.
gravity_m_s2: 9.81                 # m/s^2, standard gravity
wheel:
  mass_kg: 350.0                   # kg, M in eqs. 11-12: a quarter of a 1400 kg car (our choice)
  inertia_kg_m2: 1.2               # kg*m^2, I in eq. 11: wheel, tyre and brake disc (our choice, typical)
  radius_m: 0.30                   # m, r in eq. 13: rolling radius (our choice, typical)
slip_min_speed_m_s: 0.001           # m/s, eq. 13's denominator is max(v, r*w, this): no division by zero at standstill (our choice)
wheel_substeps: 2                  # sub-steps per control tick for wheel and vehicle (linearly implicit; ABS deceleration within 0.5% of 20 sub-steps; our choice)
stop_speed_m_s: 0.05               # m/s, the car counts as stopped below this speed (our choice)
cruise:                            # sec. 4.1: no gas pedal; released pedal -> back to the reference speed
  reference_speed_m_s: 27.7778     # m/s, 100 km/h (paper sec. 4.3)
  max_accel_m_s2: 1.0              # m/s^2, "gradually accelerated back" (our choice)
  speed_gain_1_s: 0.5              # 1/s, accel command = gain * (v_ref - v), clipped (our choice)
  release_stroke_m: 0.002          # m, the pedal counts as released below this stroke (our choice)
lead_car:
  width_m: 1.8                     # m, the visual-angle cue 2*atan(w/(2d)) (our choice, a mid-size car)
  road_use_fraction: 0.9           # the lead car decelerates at most this fraction of mu_peak*g (our choice: it has ABS)
surfaces:                          # Burckhardt: mu(s) = c1*(1 - exp(-c2*s)) - c3*s (Burckhardt 1993, via Kiencke & Nielsen, Automotive Control Systems)
  dry:
    description: dry asphalt (Burckhardt); peak mu 1.17 at slip 0.17, locked mu 0.76
    c1: 1.2801        # -, Burckhardt c1 (maximum of the curve without the c3 term)
    c2: 23.99       # -, Burckhardt c2 (shape: how fast mu rises with slip)
    c3: 0.52        # -, Burckhardt c3 (fall-off beyond the peak)
    wet_icy: false
  wet:
    description: >-
      the paper's wet/icy road: Burckhardt's wet cobblestone; peak mu 0.38 at slip 0.14,
      locked mu 0.28 (our choice: slippery enough to be told apart, peak above the ABS slip threshold)
    c1: 0.4004        # -, Burckhardt c1 (maximum of the curve without the c3 term)
    c2: 33.708       # -, Burckhardt c2 (shape: how fast mu rises with slip)
    c3: 0.1204        # -, Burckhardt c3 (fall-off beyond the peak)
    wet_icy: true
  wet_asphalt:
    description: wet asphalt (Burckhardt); peak mu 0.80 at slip 0.13
    c1: 0.857        # -, Burckhardt c1 (maximum of the curve without the c3 term)
    c2: 33.822       # -, Burckhardt c2 (shape: how fast mu rises with slip)
    c3: 0.347        # -, Burckhardt c3 (fall-off beyond the peak)
    wet_icy: true
  snow:
    description: >-
      snow (Burckhardt); peak mu 0.19 at slip 0.06 -- below the ABS slip threshold in
      config/brake.yaml, so that threshold ABS cannot hold this peak (see README)
    c1: 0.1946        # -, Burckhardt c1 (maximum of the curve without the c3 term)
    c2: 94.129       # -, Burckhardt c2 (shape: how fast mu rises with slip)
    c3: 0.0646        # -, Burckhardt c3 (fall-off beyond the peak)
    wet_icy: true
