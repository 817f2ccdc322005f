# The paper's protocol for one subject (sec. 4.3): practice, then three experiments of
# about 10 minutes each with 5-minute breaks between them.  Run it with
#   bbw-sim session --subject ID --protocol park2005 --rig sim
# Models are those of config/models.yaml (Models 1-5 of sec. 4.2); situations those of
# scenarios/paper.yaml (the four of sec. 4.3).  Schema: bbw_sim/session/protocol.py.
#
# Which models each experiment ran (our reading of sec. 4.3-4.4; the figures' graphics are
# not in our copy of the paper, only their captions and the text about them):
# 1. phase-plane: Models 2, 3 and 4.  Fig. 12 and Table 1: "Plots are presented for Models
#    2, 3 and 4, where pedal stiffness changes depending on road conditions."
# 2. road-awareness: Models 1-5.  Fig. 13 ("Road condition awareness results"): the text says
#    "the ratings were considerably higher for Models 3 and 4", i.e. than for the other
#    models, and sec. 4.4 opens "The performance of the five test models were compared in
#    terms of ... road condition awareness and situation adaptability": all five were rated.
# 3. situation-adaptation: Models 1-5.  Fig. 14: "the sum across all situations for each
#    driver and model.  Model 3 and Model 4 had high ratings ...  Model 1 showed the largest
#    variation among drivers."
# The road-condition question follows every trial of every experiment: "The drivers were
# questioned on road surface conditions perceived and reported immediately after each
# braking situation" (sec. 4.4); Fig. 13 sums "across all situations in the specified
# experiments".
#
# Repeats, so that each experiment lasts about 10 minutes at real speed.  Simulated trial
# time, measured with the simulated driver (bbw_sim.timebase.simulated.run_trial, 3 seeds per
# model and situation, scenarios/paper.yaml: lead brakes at 3-8 s, stopped_hold_s 0.5 s):
# gentle-dry 21.8 s, gentle-wet 21.9 s, emergency-dry 10.1 s, emergency-wet 15.2 s, mean
# 17.3 s; with estimate.trial_setup_s and estimate.rating_prompt_s below a trial takes
# about 22.3 s of real time.  tests/session/test_protocol.py measures this again (6-14 min).
name: park2005
description: "Park (2005), sec. 4.3: practice, then the phase-plane, road-condition-awareness and situation-adaptation experiments"
break_s: 300.0            # s, "5-minute breaks between them" (sec. 4.3), after experiments 1 and 2
end_screen_s: 5.0         # s, how long a real subject sees the end screen (our choice)
on_rig_fault: stop        # a rig fault aborts the trial (motor off) and stops the session: the experimenter checks
                          # the rig, then --resume runs that trial again (continue: go on, the trial logged unscored)
estimate:                 # used only to estimate and print durations, never to time anything
  rating_prompt_s: 4.0    # s, reading the five responses and pressing a key (our choice: "a few seconds")
  trial_setup_s: 1.0      # s, from the end of one trial to the start of the next (our choice)
practice:
  # "They were then given unlimited practice sessions until they felt confident to manipulate
  # the brake pedal in a variety of situations that would appear in actual experiments"
  # (sec. 4.3): every model in every situation.  A real subject repeats practice until it
  # presses continue; the simulated subject runs simulated_trials.
  models: [1, 2, 3, 4, 5]
  situations: [gentle-dry, gentle-wet, emergency-dry, emergency-wet]
  simulated_trials: 20    # trials, each model x situation once (our choice); about 7.4 min
  ask_road: true          # the subject rehearses the question too (our choice); practice is never analysed
  continue_prompt_s: 5.0  # s, after each practice trial a real subject may press Enter this long to start the
                          # experiments; otherwise practice goes on (our choice)
experiments:
  - name: phase-plane
    description: "Pedal-depression phase plane on dry and wet/icy roads (Fig. 12, Table 1)"
    models: [2, 3, 4]
    situations: [gentle-dry, gentle-wet, emergency-dry, emergency-wet]
    # 3 models x 4 situations x 2 = 24 trials x 22.3 s = about 8.9 min (3 repeats: 13.4 min).
    # 2 repeats also give Table 1's "four independent plots ... for each driver on each road
    # condition": 2 situations per road x 2.
    repeats: 2
    ask_road: true
    target_minutes: 10.0  # min, "Each experiment was conducted for about 10 minutes" (sec. 4.3)
  - name: road-awareness
    description: "Road-condition estimates, scored +2..-2 (sec. 4.3, Fig. 13)"
    models: [1, 2, 3, 4, 5]
    situations: [gentle-dry, gentle-wet, emergency-dry, emergency-wet]
    # 5 models x 4 situations x 1 = 20 trials x 22.3 s = about 7.4 min (2 repeats: 14.9 min,
    # further from 10).
    repeats: 1
    ask_road: true
    target_minutes: 10.0  # min, sec. 4.3
  - name: situation-adaptation
    description: "Situation adaptation, rated 0..2 per trial (sec. 4.3, Fig. 14)"
    models: [1, 2, 3, 4, 5]
    situations: [gentle-dry, gentle-wet, emergency-dry, emergency-wet]
    # 20 trials x 22.3 s = about 7.4 min, as road-awareness.
    repeats: 1
    ask_road: true
    target_minutes: 10.0  # min, sec. 4.3
