# The virtual pedal-motor plant: what a real rig's mechanics look like to the
# controller.  Used by `bbw-sim plant` and by simulated-time trials.
pedal_mass_kg: 0.6               # kg, pedal arm and pad, at the pad (our choice)
motor_inertia_kg_m2: 0.0004      # kg*m^2, AC motor rotor; reflected to the pad as J / lever_arm^2 (our choice)
coulomb_friction_n: 2.0          # N, pivot and motor friction at the pad (our choice)
viscous_friction_n_s_per_m: 5.0  # N*s/m, at the pad (our choice)
end_stop_stiffness_n_per_m: 1000000.0 # N/m, rubber end stops at 0 and max stroke (our choice)
end_stop_damping_n_s_per_m: 800.0     # N*s/m, damping ratio ~0.5 with the pedal mass (our choice)
watchdog_s: 0.005                # s, no MotorCommand for this long: the plant drops torque
torque_limit_nm: 150.0           # N*m, the drive's push limit: whatever MotorCommand arrives, the plant applies at most this (equal to controller.yaml's max_torque_nm; our choice)
pull_limit_nm: 2.5               # N*m, the drive's pull limit toward the floor (equal to controller.yaml's max_pull_torque_nm; our choice)
max_slew_nm_per_s: 20000.0       # N*m/s, the drive's torque slew limit (equal to controller.yaml's, so an in-limit command is applied exactly)
friction_smoothing_m_s: 0.002    # m/s, v_s: Coulomb friction is F_c*u/sqrt(1+u^2), u = v/v_s: no stick-slip chatter at rest (our choice)
substeps: 5                      # integration sub-steps per 1 ms tick (contact and end stops are stiff; our choice)
loop_cpu: 1                      # the CPU the plant's 1 kHz loop is pinned to (the simulator takes 0; our choice)
