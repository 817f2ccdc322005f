"""A subject's whole session: the protocol and its seeded, resumable plan
(:mod:`.protocol`), the scores of section 4.3 (:mod:`.scoring`), and the runner that
puts a subject through the plan.

Pure where it can be: the protocol and the scores read no clock and do no I/O
beyond reading the protocol file; the same protocol and seed always give the same plan.
"""
