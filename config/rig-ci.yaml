# The CI test bus: python-can udp_multicast inside the bbw-ci network namespace
# (tools/ci-bus prepares it).  The rig at the other end is the virtual plant
# (bbw-sim plant, plant.yaml); the controller values are controller.yaml's.
name: ci-virtual-rig
dbc: ../hw/pedal_rig.dbc         # relative to this file's folder
bus:
  interface: udp_multicast
  channel: 239.74.163.2          # IPv4 multicast group; only ever used inside the private namespace
  bitrate: 1000000               # bit/s; ignored by udp_multicast, kept equal to the real rig
loop_cpu: 0                       # the CPU the 1 kHz loop is pinned to; the plant takes the other (plant.yaml): a pinned loop is late less often
lock_memory: false               # the CI bus needs no mlockall (its timing figures are met without)
