# The CI test bus: python-can udp_multicast inside the bbw-ci network namespace
# (tools/ci-bus prepares it), or vcan0 where the kernel has it.  The same
# controller limits as config/rig.yaml; the rig at the other end is the virtual
# plant (bbw-sim plant, config/plant.yaml).
name: ci-virtual-rig
dbc: hw/pedal_rig.dbc
bus:
  interface: udp_multicast
  channel: 239.74.163.2          # IPv4 multicast group; only ever used inside the private namespace
  bitrate: 1000000
controller:
  lever_arm_m: 0.25
  max_torque_nm: 150.0
  max_slew_nm_per_s: 20000.0
  velocity_filter_cutoff_hz: 40.0
  watchdog_s: 0.005
control_rate_hz: 1000.0
display_rate_hz: 20.0
loop_cpu: 0                       # the CPU the 1 kHz loop is pinned to; the plant takes the other (config/plant.yaml). Measured: p99 lateness 20 -> 5 us
lock_memory: false               # the CI bus needs no mlockall (the figures in README were measured without)
