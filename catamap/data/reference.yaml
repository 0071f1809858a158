# The reference robot of MODEL.md (the CAMBADA set-up), perfectly aligned.
catamap: 1
camera:
  image_size_px: [640, 480]
  pixel_pitch_mm: [0.00465, 0.00465]
  focal_mm: 4.56                 # htf
  flip_horizontal: false
  ccd_offset_mm: [0.0, 0.0]      # (dx, dz)
  ccd_rotation_deg: [0.0, 0.0, 0.0]   # (alpha about Y, beta about X, gamma about Z)
lens:
  radial_correction: [0.0, 0.0, 0.001, 0.0045]   # k0..k3, theta in radians
mirror:
  profile: hyperbolic
  A_mm2: 1000.0
  B_mm2: 1000.0
  rim_radius_mm: 35.0
  apex_height_mm: 110.0          # mtf
  axis_offset_mm: [0.0, 0.0]     # (mcx, mcz)
ground:
  mirror_height_mm: 680.0        # hmf
  tilt_deg: [0.0, 0.0]           # (tau_x, tau_z)
robot:
  center_offset_mm: [0.0, 0.0]   # (ox, oy), robot frame
