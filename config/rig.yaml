# A real AC-motor pedal rig on SocketCAN (can0).  See hw/README.md.
name: lab-rig
dbc: hw/pedal_rig.dbc            # relative to the repository root, or absolute
bus:
  interface: socketcan           # any python-can interface name
  channel: can0                  # the SocketCAN network interface of the adapter
  bitrate: 1000000               # bit/s; CAN classic at 1 Mbit/s (hw/README.md: bus load)
controller:
  lever_arm_m: 0.25              # m, motor shaft to pedal pad: torque = force * lever arm (our rig; measure yours)
  max_torque_nm: 150.0           # N*m, never commanded beyond this (rig safety, our choice: 600 N at the pad)
  max_slew_nm_per_s: 20000.0     # N*m/s, torque slew limit (rig safety, our choice)
  velocity_filter_cutoff_hz: 40.0  # Hz, first-order low-pass on the differentiated stroke (our choice)
  watchdog_s: 0.005              # s, no valid PedalState for this long: zero torque and a fault (issue 3)
control_rate_hz: 1000.0          # Hz, pedal impedance loop (paper sec. 4.1: PC-controlled AC motor)
display_rate_hz: 20.0            # Hz, paper sec. 4.1: "about 20 frames/sec"
loop_cpu: null                    # pin the 1 kHz loop to this CPU (best: one isolated with isolcpus=); null: not pinned
lock_memory: true                # mlockall: no page faults in the 1 kHz loop (needs root or CAP_IPC_LOCK; a warning otherwise)
