"""The pedal rig on CAN: frame codec from hw/pedal_rig.dbc (codec), bus from config (bus),
generated protocol tables for hw/README.md (dbc_table), impedance controller (controller)."""
