# distill sim's default: the closed-loop corridor (nav_corridor: 12 m long, 1.2 m passable)
# with three pillars standing 0.45 m out of alternating walls (ours, not the paper's): on the
# centre line the footprint would hit them, so the depth source decides whether the robot
# gets through the 0.75 m gaps. scene=nav_corridor is the paper's empty corridor.
name: nav_corridor
length: 12.0
width: 1.2
height: 2.5
end_margin: 0.6
floor: floor_tile_matte
pillars: [[3.0, 1, 0.45, 0.4], [6.0, -1, 0.45, 0.4], [9.0, 1, 0.45, 0.4]]
