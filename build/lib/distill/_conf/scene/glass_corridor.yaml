# The worst case: glass doors and walls on both sides, polished floor (ToF about 78 % invalid).
name: glass_corridor
length: 24.0
width: 2.2
height: 2.7
room_depth: 6.0
dark_interior_fraction: 0.8
pedestrians: 1
floor: floor_stone_polished
light_spacing: 4.0
turn_margin: 5.0      # the robot turns round this far from the end walls
