# The paper's protocol (sec. 4.3): follow a lead car at 100 km/h with a 2 s
# headway; at a random time the lead car brakes to a stop, gently or in an
# emergency, on a dry or a wet/icy road.  Four situations.
initial_speed_m_s: 27.7778         # m/s, 100 km/h
headway_s: 2.0                     # s, initial gap = headway * speed = 55.6 m
lead_brake_time_s: [3.0, 8.0]      # s, the lead car brakes at a uniformly random time in this range (our choice)
max_trial_s: 60.0                  # s, a trial ends by this time whatever happens
stopped_hold_s: 0.5                # s, the trial goes on this long after the car stops (our choice)
behaviours:
  gentle:
    decel_m_s2: 2.0                # m/s^2, gentle braking of the lead car (our choice)
  emergency:
    decel_m_s2: 9.0                # m/s^2, emergency braking, limited by the road (vehicle.yaml lead_car.road_use_fraction)
situations:
  gentle-dry:     {lead: gentle, road: dry}
  gentle-wet:     {lead: gentle, road: wet}
  emergency-dry:  {lead: emergency, road: dry}
  emergency-wet:  {lead: emergency, road: wet}
