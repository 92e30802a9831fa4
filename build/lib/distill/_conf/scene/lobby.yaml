# A hall with a matte floor and many moving pedestrians; the ToF is healthy.
name: lobby
size_x: 10.0
size_y: 8.0
height: 3.0
pedestrians: 10
furniture_groups: 3
floor: floor_tile_matte
