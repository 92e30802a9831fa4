# Hazard routes (distill/data/synthetic/hazard_route.py): narrow corridors holding what the
# 2D LiDAR (scan plane 0.20 m) and the ToF miss, standing in the path: clear glass panes and
# glass doors ajar, dark boxes under the scan plane, benches whose board sits between 0.20
# and 0.50 m on thin legs, dark cabinets, stretches of polished stone floor and a person
# crossing. One layout per layout_seed, apart from the episode seed:
#   distill sim scene=hazard_route scene.layout_seed=3 config=[L,L+S,L+D]
#   distill sim scene=hazard_route layouts=[0,1,2,3,4] seeds=4
name: hazard_route
layout_seed: 0          # null: drawn from the world's seed and sequence (a synth store of
                        # many layouts)
length: 14.0
width: [1.55, 1.7]    # between the walls (m): a range is drawn per layout, off the
                      # costmap's 5 cm lattice as real walls are; a number fixes it
height: 2.5
end_margin: 0.6
floor: floor_tile_matte
polished_floor: floor_stone_polished
polished_fraction: 0.5  # share of the length with the polished floor
stations: 4             # hazard stations; at least one glass and one low (box or bench)
kinds: [glass_pane, glass_door, low_box, bench, dark_block]
first_x: 2.5
spacing: [2.4, 3.2]     # metres between stations
gap: [0.85, 0.95]       # passable width beside a station
low_height: [0.08, 0.16]    # top of a low box (under the LiDAR's 0.20 m)
board_height: [0.26, 0.45]  # top of a bench's board
pedestrians: 1          # people crossing the corridor (doorway to doorway)
