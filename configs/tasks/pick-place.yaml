# Pick-and-place succeeds when the object ends within 15 cm of the table, within 8 cm of the
# demonstration's final position, and within 45° of upright (paper §4.1).
task: pick-place
max_height_m: 0.15
max_distance_m: 0.08
max_tilt_deg: 45
