# Poor light: under-exposed, warm (tungsten-like) white balance, more noise,
# a wider aperture (more defocus) and JPEG compression.
scene: 1
name: poor-light
calibration: reference
field: msl2023
pose: {x_mm: -2500, y_mm: 1500, heading_deg: 120}
seed: 5
lighting: {exposure: 0.45, white_balance: [1.25, 1.0, 0.7]}
noise: {sigma_dn: 5.0, shot_dn: 1.5}
blur: {aperture_mm: 4.5}
vignetting: 0.55
jpeg_quality: 80
