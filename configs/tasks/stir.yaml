# Stirring succeeds with a path of more than 10 cm inside a cylinder of height 8 cm and radius
# 15 cm (the pot), placed where the demonstration stirred (paper §4.1).
task: stir
min_path_m: 0.10
region_height_m: 0.08
region_radius_m: 0.15
