# The CI test bus where the kernel has virtual CAN: SocketCAN on vcan0
# (tools/ci-bus setup creates it; BBW_CI_BUS=vcan).  Same controller limits as
# config/rig.yaml; the rig at the other end is the virtual plant
# (bbw-sim plant, config/plant.yaml).  Without vcan, config/rig-ci.yaml is used.
name: ci-virtual-rig-vcan
dbc: hw/pedal_rig.dbc
bus:
  interface: socketcan
  channel: vcan0
  bitrate: 1000000               # bit/s; ignored by vcan, kept equal to the real rig
controller:
  lever_arm_m: 0.25
  max_torque_nm: 150.0
  max_slew_nm_per_s: 20000.0
  velocity_filter_cutoff_hz: 40.0
  watchdog_s: 0.005
control_rate_hz: 1000.0
display_rate_hz: 20.0
loop_cpu: 0                       # as config/rig-ci.yaml
lock_memory: false               # the CI bus needs no mlockall (the figures in README were measured without)
