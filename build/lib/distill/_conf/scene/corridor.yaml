# Corridor with a polished floor, glass-walled rooms with furniture behind, doors, clutter
# and a few pedestrians: the paper's Femto Bolt corridor (ToF about 45 % invalid).
name: corridor
length: 30.0
width: 2.4
height: 2.7
room_depth: 4.0
glass_fraction: 0.7
doors: 5
dark_door_fraction: 0.4
clutter: 6
pedestrians: 3
floor: floor_tile_polished
light_spacing: 3.0
turn_margin: 5.0      # the robot turns round this far from the end walls
