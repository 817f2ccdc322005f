# Brake chain of the simulator (paper sec. 4.1.2): booster (eq. 14), master
# cylinder, hydraulics (eq. 15), brake torque (eq. 16) and the threshold ABS.
booster:                           # eq. 14: F/X = K1 / (tau1 s + 1)
  gain_n_per_m: 26000.0            # N/m, K1: 2600 N booster output at 0.1 m stroke (our choice)
  time_constant_s: 0.04            # s, tau1 (our choice, typical vacuum booster lag)
master_cylinder_area_m2: 3.3e-4    # m^2, P* = F / A_mc (eq. 4 with spring and friction neglected; 20.6 mm bore)
hydraulics:                        # eq. 15: P/P* = K2 / (tau2 s + 1) (Tabe et al. 1985)
  gain: 1.0                        # K2, dimensionless (our choice)
  time_constant_s: 0.03            # s, tau2 (our choice)
brake_gain_nm_per_pa: 2.5e-4       # N*m/Pa, K in eq. 16: T = K p (our choice: 1970 N*m at full stroke, locks the wheel on dry)
abs:                               # sec. 4.1.2: "when the wheel slip exceeded a threshold, brake pressure was relieved"
  slip_release: 0.13               # relieve pressure above this slip: below the friction peak of dry (0.17) and wet (0.14); tuned with the three below for ~10 Hz cycles near the peak (our choice)
  slip_reapply: 0.08               # reapply pressure once the slip has recovered below this (our choice)
  dump_time_constant_s: 0.04       # s, pressure decay through the dump valve (our choice, tuned for ~10 Hz cycles)
  # Reapply as production ABS does it (Bosch: pressure build-up in two stages after each release,
  # a fast one up to part of the pressure that locked the wheel, then a slow stepped rise until the
  # wheel slips again; Bosch Automotive Handbook, "Antilock braking system", control cycle): the
  # modulation runs from the lock pressure of the last cycle, never from the pedal, so once ABS is
  # active further stroke makes no difference (paper sec. 3.2)
  rebuild_fraction: 0.8            # -, fast rebuild up to this fraction of the lock pressure (our choice)
  rebuild_rate_1_s: 20.0           # 1/s, the fast rebuild: this fraction of the lock pressure per second (our choice; near eq. 15's 1/tau2)
  ramp_rate_1_s: 3.0               # 1/s, then a slow rise of this fraction of the lock pressure per second (our choice, ~10 Hz cycles)
  min_speed_m_s: 1.0               # m/s, ABS is off below this speed, like real ABS below ~4 km/h (our choice)
  release_pressure_pa: 2.0e5       # Pa, master pressure below which the driver has released: ABS goes inactive (our choice)
