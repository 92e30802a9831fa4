# Simulated RGB camera and shading (distill/data/synthetic/rgb.py: RgbConfig).
auto_exposure: true          # scale each frame's log-average luminance to ae_target
ae_target: 0.18              # linear log-average luminance after auto-exposure
exposure: 1.0                # fixed linear gain (times auto-exposure when on)
exposure_jitter: 0.15        # per-frame exposure factor, log-uniform in exp(+-jitter)
white_balance_jitter: 0.04   # per-frame red / blue gains, log-uniform in exp(+-jitter)
gamma: 2.2
vignetting: 0.3              # brightness loss in the corners
full_well: 1500.0            # electrons at full scale (shot noise); 0 = no shot noise
read_noise: 0.004            # std, fraction of full scale
background: [0.02, 0.02, 0.025]  # linear radiance where rays hit nothing
light_min_distance: 0.3      # m, caps inverse-square near a lamp
light_radius: 0.2            # m, lamp size: bounds the brightness of mirror images
max_lights: 6                # lights shaded per frame, the rest join the ambient; 0 = all
min_specular: 0.05           # surfaces with a lower specular share get no highlight
glass_f0: 0.05               # glass reflectance at normal incidence (Schlick)
floor_f0: 0.04               # same for opaque specular surfaces (polished floors)
reflection_gain: 0.8         # brightness of the mirrored scene mean
texture_contrast: 1.0        # scales all procedural texture contrast
grout_width: 0.006           # m, tile grout lines
object_tint: 0.06            # per-object albedo variation
