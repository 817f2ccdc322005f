# The impedance controller (bbw_sim/models/impedance.py) and its torque limits.
# These are the values of the virtual rig (simulated time, the CI plant); a real
# rig's config (config/rig.yaml) may override any of them under 'controller:'
# with its own measured values.
lever_arm_m: 0.25                # m, motor shaft to pedal pad: torque = force * lever arm (our rig; measure yours)
max_torque_nm: 150.0             # N*m, never commanded beyond this (rig safety, our choice: 600 N at the pad)
max_slew_nm_per_s: 20000.0       # N*m/s, torque slew limit (rig safety, our choice)
velocity_filter_cutoff_hz: 40.0  # Hz, first-order low-pass on the differentiated stroke (our choice)
watchdog_s: 0.005                # s, no valid PedalState for this long: zero torque and a fault (issue 3)
