# Simulated Femto Bolt-like ToF camera registered to the RGB camera
# (distill/data/synthetic/tof.py: TofConfig; keys == dataclass fields).
# Amplitudes are in units of a white fronto-parallel target at 1 m on the optical axis.
gain: 1.0                    # amplitude of that target
cos_power: 1.0               # exponent of cos(incidence) in the diffuse return
amplitude_threshold: 0.008   # weaker returns -> invalid (reason 1; 5 on glass)
amplitude_ref: 1.0           # range noise = range_noise * range at this amplitude
saturation_amplitude: 6.0    # diffuse + mirror return above -> saturated (reason 6)
specular_gain: 50.0          # mirror return relative to a diffuse one
specular_lobe: 0.2            # multiplies material shininess for the mirror lobe (the ToF
                             # lobe is wider than the visible highlight)
min_range: 0.25              # m, z-depth (reason 3)
max_range: 5.0               # m, z-depth (reason 2)
mask_shape: ellipse          # ellipse | hexagon | none (reason 4 outside)
mask_half_width: 1.2         # half axes in normalised image coords, image edges = +-1
mask_half_height: 1.25
illum_falloff: 0.6           # illum = exp(-falloff * rho^2), rho = 1 on the mask edge
glass_ir_transmission: 0.45  # glass IR transmission relative to its visible transmission
glass_fresnel_f0: 0.04       # glass reflectance at normal incidence (Schlick)
amplitude_noise: 0.12        # per-pixel log-normal amplitude noise (flicker near threshold)
amplitude_frame_jitter: 0.03 # per-frame log-normal amplitude jitter
range_noise: 0.0015          # sigma = k * range / sqrt(A / amplitude_ref)
range_noise_min: 0.0005      # m
range_noise_max: 0.08        # m
edge_jump: 0.1               # relative 2nd difference of 1/z along a row/column: depth edge
mixed_prob: 0.6              # edge pixel mixes foreground and background
flying_removal_prob: 0.5     # mixed pixel dropped by the flying-pixel filter (reason 7)
conf_amplitude_low: 0.004    # amplitude of confidence 0 (log ramp)
conf_amplitude_high: 0.05    # amplitude of confidence 1
