# Varied furnished rooms with full depth: the general indoor set (NYU's role).
# Ranges are sampled per sequence, so every sequence is a different room.
name: rooms
size_x: [3.5, 6.5]
size_y: [3.0, 5.0]
height: [2.4, 2.9]
pedestrians: [0, 2]
furniture: [4, 8]
glass_probability: 0.15
