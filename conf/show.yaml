# distill data show: a contact sheet PNG of frames of a frame store (distill/data/show.py).
# distill data show store=<dir> [frame=seq/index | frame=index | frame=[a/0,a/5]] [out=...]
store: ???          # frame store folder (the CLI also takes it as the first positional argument)
frame: null         # null: `count` evenly spaced frames; seq/index, a bare index, or a list
count: 4            # frames shown when frame is null
split: null         # with frame null: pick the frames from this split of dataset.yaml
out: null           # PNG path; null: <store>/contact_sheet.png
max_depth: 6.0      # metres at the top of the shared depth colour scale (0..max_depth)
lidar_extent: null  # half-width of the LiDAR top view in metres; null: the farthest return of
                    # the frames shown (one range for every row)
panel_height: 1.6   # inches per panel (width follows the camera aspect)
dpi: 100
hybrid: {}          # overrides of distill.data.hybrid.HybridConfig fields (empty: its defaults)
