# The "knocked" robot: the reference robot of MODEL.md knocked out of alignment,
# every value inside MODEL.md's "How far real robots are knocked" ranges:
# a CCD offset, 2 degrees of sensor tilt, 1 degree of ground tilt and a
# mirror-axis offset, plus a little sensor spin and robot-centre offset.
catamap: 1
camera:
  image_size_px: [640, 480]
  pixel_pitch_mm: [0.00465, 0.00465]
  focal_mm: 4.56
  flip_horizontal: false
  ccd_offset_mm: [0.08, -0.06]        # (dx, dz): about +17 px, -13 px
  ccd_rotation_deg: [3.0, 2.0, -1.0]  # alpha spin, beta 2 degrees of tilt, gamma
lens:
  radial_correction: [0.0, 0.0, 0.001, 0.0045]
mirror:
  profile: hyperbolic
  A_mm2: 1000.0
  B_mm2: 1000.0
  rim_radius_mm: 35.0
  apex_height_mm: 110.0
  axis_offset_mm: [1.5, -1.0]         # (mcx, mcz)
ground:
  mirror_height_mm: 680.0
  tilt_deg: [1.0, 0.0]                # 1 degree of ground tilt (tau_x)
robot:
  center_offset_mm: [10.0, -5.0]
