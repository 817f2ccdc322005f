# The CI test bus where the kernel has virtual CAN: SocketCAN on vcan0
# (tools/ci-bus setup creates it; BBW_CI_BUS=vcan).  Without vcan, rig-ci.yaml
# is used.  The rig at the other end is the virtual plant (plant.yaml).
name: ci-virtual-rig-vcan
dbc: ../hw/pedal_rig.dbc         # relative to this file's folder
bus:
  interface: socketcan
  channel: vcan0
  bitrate: 1000000               # bit/s; ignored by vcan, kept equal to the real rig
loop_cpu: 0                       # as rig-ci.yaml
lock_memory: false               # the CI bus needs no mlockall
