# The simulated driver: the leg of sec. 2.2 (equilibrium-point control, Fig. 6-7)
# and the decisions of a subject who sees only the lead car's size and the
# speedometer (sec. 4.1).
leg:                               # mass-spring-damper driven by the CNS command x0(t) (Won & Hogan 1995; Park 1999)
  mass_kg: 6.0                     # kg, effective foot and shank mass at the pad (our choice)
  stiffness_n_per_m: 4000.0        # N/m, leg stiffness about the equilibrium point (our choice)
  damping_n_s_per_m: 220.0         # N*s/m, damping ratio ~0.7 with the mass above (our choice)
  max_force_n: 350.0               # N, the most the leg pushes (our choice; drivers brake with 200-800 N)
  max_pull_n: 100.0                # N, the most the leg pulls the foot back (our choice)
  rest_position_m: -0.06           # m, the foot rest, 6 cm before the pedal pad at zero stroke (our choice)
  contact_stiffness_n_per_m: 150000.0   # N/m, shoe sole against the pad (our choice)
  contact_damping_n_s_per_m: 300.0      # N*s/m (our choice)
emergency:                         # sec. 2.2: preprogrammed, x0 far beyond the maximum stroke
  command_m: 0.30                  # m, final CNS command, 3x the maximum stroke (our choice)
  movement_time_s: 0.25            # s, minimum-jerk duration of the reach (our choice)
normal:                            # sec. 2.2: x0 below 10 cm, modulated by overlapping minimum-jerk submovements
  movement_time_s: 0.40            # s, duration of each submovement (our choice)
  max_command_m: 0.095             # m, normal braking keeps x0 below 10 cm (sec. 2.2)
  decel_per_stroke_m_s2_per_m: 180.0  # m/s^2 per m, the driver's learned stroke->deceleration map (dry road, nominal pedal; our choice)
  decel_gain_m_per_m_s2_s: 0.004   # m/(m/s^2)/s, integral correction of the stroke from the deceleration error (our choice)
  target_stop_gap_m: 4.0           # m, where the driver aims to stop behind the lead car (our choice)
  min_planning_gap_m: 0.5          # m, the smallest remaining distance the driver plans with (our choice)
  hold_stroke_m: 0.010             # m, the least stroke a driver keeps when stopping behind a stopped car or crawling (our choice)
  hold_below_speed_m_s: 3.0        # m/s, ... i.e. below this own speed (our choice)
decision:
  perception_period_s: 0.05        # s, the driver sees the 20 Hz display
  reaction_time_s: 0.75            # s, from detecting the lead car's braking to moving the foot (our choice, typical 0.7-1.5 s)
  reaction_time_sd_s: 0.10         # s, trial-to-trial spread of the reaction time (normal, drawn from the trial's seed; our choice)
  estimation_window_s: 0.25        # s, the driver judges closing speed and decelerations over this window (our choice)
  looming_threshold_1_s: 0.03      # 1/s, (d theta/dt)/theta above which the driver sees the lead car closing (our choice)
  emergency_decel_m_s2: 5.0        # m/s^2, a required deceleration above this triggers emergency braking (our choice)
  release_when_stopped: false      # keep the pedal pressed at standstill (the trial ends there)
