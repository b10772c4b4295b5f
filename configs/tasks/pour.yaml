# Pouring succeeds when the up axis tilts more than 60° from its start, toward the
# start-to-goal direction, ending within 8 cm of the final position (paper §4.1).
task: pour
min_tilt_deg: 60
max_distance_m: 0.08
