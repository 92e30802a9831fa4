# The paper's deployment augmentation (V5 onward) plus horizontal flip.
# Ranges are the paper's (rotation +-10 deg, scale 0.85-1.15); the probabilities, blur sigma,
# JPEG quality and cutout sizes are our choice (the paper gives none).
# Geometry moves every map (nearest); blur/JPEG/cutout/colour touch the image only;
# cutout keeps the targets under the hole (image-only occlusion). See distill/data/augment.py.
hflip_p: 0.5
rotate_p: 0.5
rotate_deg: 10.0
scale_p: 0.5
scale_range: [0.85, 1.15]      # > 1 zooms in; metric depth values are kept (focal change)
blur_p: 0.3
blur_sigma: [0.1, 1.5]         # pixels at the training size
jpeg_p: 0.3
jpeg_quality: [30, 90]
cutout_p: 0.3
cutout_holes: [1, 3]
cutout_size: [0.1, 0.3]        # side of a hole as a fraction of the image side
color_p: 0.0                   # colour jitter is not in the paper's set; off by default
brightness: 0.2
contrast: 0.2
saturation: 0.2
