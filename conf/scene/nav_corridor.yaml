# The closed-loop test corridor: 12 m long, 1.2 m passable, walls on both sides.
name: nav_corridor
length: 12.0
width: 1.2
height: 2.5
end_margin: 0.6
floor: floor_tile_matte
pillars: []             # [x, side +1|-1, depth, length]: pillars out of the walls (none here)
