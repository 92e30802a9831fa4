# No augmentation (distill.data.augment.AugConfig with every probability 0).
hflip_p: 0.0
rotate_p: 0.0
rotate_deg: 10.0
scale_p: 0.0
scale_range: [0.85, 1.15]
blur_p: 0.0
blur_sigma: [0.1, 1.5]
jpeg_p: 0.0
jpeg_quality: [30, 90]
cutout_p: 0.0
cutout_holes: [1, 3]
cutout_size: [0.1, 0.3]
color_p: 0.0
brightness: 0.2
contrast: 0.2
saturation: 0.2
