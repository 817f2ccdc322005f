# The subject's display: lead car as distance cue, speedometer, rating prompt.
# Validated by bbw_sim/config/display.py (DisplayConfig).  Paper: Park 2005, sec. 4.1 and 4.3.
# The lead car's WIDTH is not here: it belongs to the physics (vehicle config lead_car.width_m)
# and is passed to the renderer by the caller (fallback 1.8 m).

window:
  width_px: 1024                 # px
  height_px: 768                 # px
  fullscreen: false              # true on the lab PC so the subject sees nothing else
  title: bbw-sim

event_poll_hz: 100.0             # Hz, keyboard polled between frames: E-stop key latency <= 10 ms

camera:
  # 40 deg is what a ~50 cm wide monitor subtends at ~70 cm viewing distance, so the lead car's
  # on-screen visual angle is its real visual angle (unit gain).  Our choice; the paper gives no FOV.
  horizontal_fov_deg: 40.0       # deg, focal_px = (width_px / 2) / tan(fov / 2)
  eye_height_m: 1.2              # m, driver's eye above the road (places the car's bottom on the road)
  horizon_fraction: 0.42         # horizon row / window height

road:
  lane_width_m: 3.6              # m, one lane; the lead car drives in its centre
  edge_line_width_m: 0.15        # m, painted edge lines

lead_car:
  height_m: 1.45                 # m, drawn height of the rear view (passenger car)
  min_detail_width_px: 10        # px, narrower than this the car is a plain box

speedometer:
  # Needle angle (math convention, counter-clockwise from 3 o'clock):
  #   angle = 90 deg + sweep/2 - sweep * (v_kmh - min_kmh) / (max_kmh - min_kmh), v clamped to range
  # so 0 km/h points to 7 o'clock (210 deg), 100 km/h straight up, 200 km/h to 5 o'clock (-30 deg).
  min_kmh: 0.0                   # km/h
  max_kmh: 200.0                 # km/h
  sweep_deg: 240.0               # deg
  major_tick_kmh: 20.0           # km/h, labelled ticks
  minor_tick_kmh: 10.0           # km/h
  radius_fraction: 0.135         # dial radius / window height
  centre_x_fraction: 0.5         # dial centre / window width
  centre_y_fraction: 0.86        # dial centre / window height

dashboard_fraction: 0.22         # bottom band (dashboard, hides the bonnet area) / window height
show_abs_lamp: false             # false in experiments: the ABS cue must come from the pedal only (Models 2-5)
show_trial_number: true          # small "trial n" in the top-left corner

colours:                         # RGB 0-255
  sky: [150, 190, 225]
  ground: [96, 128, 80]
  road: [92, 92, 96]
  road_line: [235, 235, 235]
  dashboard: [28, 28, 32]
  car_body: [30, 80, 170]        # unique in the scene (tests measure the drawn width by this colour)
  car_window: [35, 45, 60]
  car_lights: [220, 30, 30]
  car_bumper: [45, 45, 50]
  car_tyres: [15, 15, 15]
  car_plate: [240, 240, 230]
  dial_face: [12, 12, 16]
  dial_ring: [200, 200, 205]
  dial_text: [235, 235, 235]
  needle: [255, 120, 0]          # unique in the dial
  text: [250, 250, 250]
  panel: [20, 24, 40]
  estop: [210, 0, 0]
  collision: [200, 0, 0]

texts:
  idle: "Please wait for the experimenter."
  practice: "PRACTICE - follow the lead car, brake as you would on a real road"
  rating_question: "What was the road surface?  Press a key 1-5"
  break: "Break. Please rest; the session goes on by itself."
  break_left: "{minutes}:{seconds:02d} left"   # the break's countdown (minutes, seconds)
  end: "End of the session. Thank you!"
  collision: "COLLISION"
  estop: "E-STOP  -  pedal motor off"
  estop_requested: "E-STOP requested"
  estop_hint: "Esc or E: emergency stop"

# Extra messages the control loop can show by index (Snapshot.message; 0 = none).
messages:
  1: "Get ready: the next situation starts in a few seconds."
  2: "Please take your foot off the pedal."
  3: "PAUSED - the pedal motor is off. Press P to continue."
  4: "Practice. Press Enter when you feel confident to start the experiments; otherwise practice goes on."
