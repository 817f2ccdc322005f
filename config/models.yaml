# The five test models of the paper, sec. 4.2.  Each names its pedal feel
# (config/pedal.yaml), whether it has ABS, its ABS vibration cue (`cue`: the pedal
# pulsation that follows the ABS pressure cycle, pedal.yaml `vibration`; `filtered`: that
# pulsation through pedal.yaml's `vibration_filter`; `none`) and when its
# pedal stiffness is scaled (the static part F(x, 0) of the feel is multiplied by
# stiffness_scale; the damping part is left as it is).
models:
  1:
    description: no ABS
    abs: false
    feel: booster
    vibration: none
    soften_on: never
  2:
    description: conventional ABS; activation cued by pedal vibration
    abs: true
    feel: booster
    vibration: cue                 # pushed back on each dump, sinking on each rebuild, at the ABS cycle frequency
    soften_on: never
  3:
    description: "ABS and a servo on pedal stiffness: 50% softer on ABS activation, no vibration (proposed design 1)"
    abs: true
    feel: booster
    vibration: none
    soften_on: abs_active
    stiffness_scale: 0.5           # "softened 50% upon activation of the ABS"
    soft_until_release_m: 0.005    # m, and soft until the driver releases the pedal below 5 mm, not only while
                                   # ABS works: ABS switches off below 1 m/s, and a pedal doubling its stiffness
                                   # under the foot at the end of each stop is no cue the paper describes (our reading)
  4:
    description: "ABS and a perfect road-surface sensor: 50% softer on a wet/icy road (proposed design 2)"
    abs: true
    feel: booster
    vibration: none                # a switch: our reading is none (design 2 is a BBW pedal like design 1, whose
                                   # pulsing is filtered out; sec. 4.2 does not say); `cue` keeps Model 2's vibration
    soften_on: wet_icy_road
    stiffness_scale: 0.5           # "the stiffness of the brake pedal was reduced by 50%"
  5:
    description: ABS with the pedal vibration filtered out
    abs: true
    feel: booster
    vibration: filtered            # what the low-pass leaves stays below the force JND (pedal.yaml vibration_filter)
    soften_on: never
