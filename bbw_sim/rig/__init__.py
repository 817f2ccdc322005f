"""The CAN edge only: the rig protocol compiled from the DBC (:mod:`.protocol`), the bus from a rig
config (:mod:`.bus`), the virtual plant process that plays the rig (:mod:`.plant`) and the generated
protocol tables of hw/README.md (:mod:`.dbc_table`).  Decisions (what torque, whether the link is
healthy) are made in :mod:`bbw_sim.models.impedance` and :mod:`bbw_sim.timebase.live`, not here."""
