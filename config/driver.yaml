# The simulated driver: the leg of sec. 2.2 (equilibrium-point control, Figs. 6-7)
# and the decisions of a subject who sees only the lead car's size and the
# speedometer (sec. 4.1).
#
# Drivers differ.  A quantity written {mean, sd, min, max} is drawn once per
# driver (normal, clipped to [min, max]) from the driver's index alone
# (`--driver N`, a session's subject), so one driver brings the same leg to
# every trial; the trial's seed adds the trial-to-trial noise
# (bbw_sim/models/population.py).  Driver 0 is the mean driver: every such
# quantity at its mean.
leg:                               # a mass-spring-damper driven by the CNS command x0(t) (Won & Hogan 1995; Park 1999)
  body_mass_kg: {mean: 75.0, sd: 10.0, min: 50.0, max: 120.0}   # kg, young adult men (the paper's nine subjects: male, mean age 25); our spread
  effective_mass_fraction: 0.094   # -, mass at the pad per body mass: foot 1.45 % + shank 4.65 % + a third of the
                                   # thigh's 10.0 % (segment fractions: Winter 2009, Biomechanics and Motor Control of
                                   # Human Movement, table 4.1; a third: a thigh swinging about the hip) = 7.1 kg at 75 kg
  stiffness_n_per_m: {mean: 1000.0, sd: 250.0, min: 400.0, max: 2000.0}  # N/m, endpoint stiffness of the whole leg
                                   # (emergency braking: no heel support, hip and knee, sec. 2.2).  Our choice of the order
                                   # that knee-joint stiffness under moderate voluntary contraction, of the order of
                                   # 100 N*m/rad (Zhang et al. 1998, J Biomech 31:71), gives over a 0.4 m shank (K = k/L^2)
  damping_ratio: {mean: 0.5, sd: 0.1, min: 0.2, max: 0.9}        # -, B = 2 zeta sqrt(K m) (our choice; joints under
                                   # voluntary contraction are under-damped)
  max_force_n: {mean: 600.0, sd: 150.0, min: 300.0, max: 1000.0}  # N, the most the leg pushes: below the maximum brake
                                   # pedal force seated drivers produce (several hundred N, Mortimer 1974, Ergonomics
                                   # 17:509); our mean and spread.  The equilibrium-point spring, not this limit, sets the
                                   # force of an emergency reach (K (x0 - x) is at most 1000 * 0.25 = 250 N for the mean driver)
  max_pull_n: 100.0                # N, the most the leg pulls the foot back (our choice)
  rest_position_m: -0.03           # m, the foot covers the brake, 3 cm before the pad at zero stroke: it is the only
                                   # pedal (sec. 4.3, speed is controlled only through the brake; our choice)
contact:                           # sole and plantar soft tissue on the pad: Hunt & Crossley (1975), F = k d (1 + c dd/dt)
  stiffness_n_per_m: 30000.0       # N/m, k: 8 mm of compression at 250 N (our choice: shoe sole and soft tissue in series
                                   # are far softer at everyday loads than the heel pad at heel-strike loads, Aerts et al. 1995)
  damping_s_per_m: 1.0             # s/m, c: restitution about 1 - (2/3) c v, 0.33 at 1 m/s (our choice: soft tissue
                                   # dissipates most of an impact; a shoe does not bounce off a pedal)
emergency:                         # sec. 2.2: preprogrammed, x0 far beyond the maximum stroke, one minimum-jerk reach
  command_m: {mean: 0.25, sd: 0.03, min: 0.15, max: 0.35}        # m, the final CNS command, 2.5x the maximum stroke (our choice)
  movement_time_s: {mean: 0.25, sd: 0.04, min: 0.15, max: 0.40}  # s, duration of the reach: foot movement times in a
                                   # braking manoeuvre of 0.22 s (men) to 0.28 s (women) (Texas A&M 1994 thesis, "A study of
                                   # factors affecting foot movement time in a braking maneuver")
  trial_cv: 0.05                   # -, trial-to-trial coefficient of variation of the reach's amplitude and duration
                                   # (motor noise grows with the command: Harris & Wolpert 1998; our value)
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
  reaction_time_s: {mean: 0.75, sd: 0.10, min: 0.40, max: 1.50}  # s, this driver's mean time from seeing the lead car
                                   # brake to moving the foot: about 0.75 s when braking is expected (Green 2000,
                                   # Transportation Human Factors 2:195); our spread between drivers
  reaction_time_trial_sd_s: 0.10   # s, trial-to-trial spread about the driver's mean (normal, from the trial's seed; our choice)
  estimation_window_s: 0.25        # s, the driver judges closing speed and decelerations over this window (our choice)
  looming_threshold_1_s: 0.03      # 1/s, (d theta/dt)/theta above which the driver sees the lead car closing (our choice)
  emergency_decel_m_s2: {mean: 3.0, sd: 0.4, min: 2.0, max: 4.5}  # m/s^2, a needed deceleration (as seen: gap, looming
                                   # rate, the lead car's deceleration) above this is an emergency: the driver reaches.
                                   # Our choice, below the 3.4 m/s^2 that most drivers exceed when they must stop for
                                   # an unexpected object (AASHTO 2011, Green Book, sec. 3.3.2)
  release_when_stopped: false      # keep the pedal pressed at standstill (the trial ends there)
road_judgement:                    # the simulated subject's answer to the road question of sec. 4.3 (bbw_sim/session/subject.py):
                                   # from the force it felt at each stroke, the deceleration it saw for the stroke and a pulsation,
                                   # each against what it learned in practice, in JND units; never from the config
  stroke_bin_edges_m: [0.005, 0.015, 0.025, 0.035, 0.045, 0.055, 0.065, 0.075, 0.085, 0.095, 0.105]
                                   # m, 1 cm bins over the 10 cm stroke (pedal.yaml max_stroke_m); the last one is the pedal at
                                   # the floor (our choice: of the order of the position JND of the leg, several mm)
  end_stop_from_m: 0.095           # m, from here the foot pushes on the end stop, not on the feel: no force cue (our choice)
  held_rate_m_s: 0.02              # m/s, the pedal counts as held below this rate: the feel's damping is then under 1 N
                                   # (pedal.yaml c8 = 40 N*s/m), so force against stroke is the static stiffness (our choice)
  min_bin_time_s: 0.1              # s, a stroke bin counts when the pedal was held in it this long (our choice)
  min_speed_m_s: 2.0               # m/s, the deceleration is read only above this speed (our choice: the stop itself is no cue)
  decel_window_s: 0.25             # s, the speed change is judged over this window (as decision.estimation_window_s); vision
                                   # integrates speed over 100-140 ms (Werkhoven, Snippe & Toet 1992, Vision Res 32:2313)
  pulsation_band_hz: [5.0, 30.0]   # Hz, the ABS cycle is 5-15 Hz (brake.yaml; ~10 Hz in the paper, sec. 4.1); the driver's own
                                   # force changes (submovements of 0.4 s, above) lie below 5 Hz (our choice)
  pulsation_window_s: 0.5          # s, the pulsation's amplitude is measured over windows this long (our choice: 5 ABS cycles)
  pulsation_min_s: 1.0             # s, a pulsation is felt when it lasts this long: one transient (a pedal yielding, a foot
                                   # landing) is none (our choice)
  force_weber_fraction: 0.07       # -, force JND ~7 % of the force (Jones 1989, "Matching forces: constant errors and
                                   # differential thresholds", Perception 18:681; Pang, Tan & Durlach 1991, Perception &
                                   # Psychophysics 49:531: 5-10 %); a pulsation is felt when its peak to peak exceeds it
                                   # (the criterion of pedal.yaml vibration_filter)
  stiffness_weber_fraction: 0.23   # -, stiffness JND ~23 % (Jones & Hunter 1990, "A perceptual analysis of stiffness", Exp
                                   # Brain Res 79:150; with the fingers Tan et al. 1995, Perception & Psychophysics 57:495,
                                   # report compliance JNDs of the same order): the pedal's 50 %
                                   # softening (Models 3, 4) is ln 2 / ln 1.23 = 3.3 JND
  decel_weber_fraction: 0.25       # -, deceleration JND.  Our choice: the simulator is fixed-base (sec. 4.1), so deceleration
                                   # is seen only, on the speedometer and in the lead car's size, and vision is poor at
                                   # acceleration: it compares early and late speeds (Gottsdanker 1956, Psychol Bull 53:477;
                                   # Simpson 1994, Vision Res 34:2547); speed modulations are detected at an SD of 17 % of the
                                   # speed (Werkhoven et al. 1992); wet/dry friction (vehicle.yaml) is 5 JND apart at this value
  pulsation_evidence_jnd: 1.0      # JND, a pulsation felt (ABS works: the wheels reached the road's limit) counts this much for
                                   # wet; ABS also works on a dry road in an emergency, so alone it gives at most "maybe" (our choice)
  maybe_jnd: 1.0                   # JND, from one JND of evidence the subject says "maybe" (a difference noticed; our choice)
  definitely_jnd: 3.0              # JND, from three JNDs "definitely" (a difference rarely missed; our choice)
