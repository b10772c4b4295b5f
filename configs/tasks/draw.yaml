# Drawing succeeds with a path of more than 20 cm inside a cylinder of height 5 cm and radius
# 12 cm (the board), placed where the demonstration drew (paper §4.1).
task: draw
min_path_m: 0.20
region_height_m: 0.05
region_radius_m: 0.12
