# The source chapter's calibration picture: the robot inside a circle of exactly
# 1 m OUTER diameter at mid-field of a lab field.  The surrounding field is the
# 6 x 4 m lab field with 125 mm lines (the chapter's field lines); no goals, so
# nothing but lines hides the ground.
field: 1
name: cambada-lab
length_mm: 6000
width_mm: 4000
line_width_mm: 125
border_mm: 500
rectangles:
  - {center_mm: [0, 0], outer_size_mm: [6000, 4000]}
segments:
  - {from_mm: [0, -1937.5], to_mm: [0, -437.5]}   # halfway line, broken by the 1 m circle
  - {from_mm: [0, 437.5], to_mm: [0, 1937.5]}
circles:
  - {center_mm: [0, 0], outer_radius_mm: 500}   # the 1 m circle around the robot
  - {center_mm: [0, 0], outer_radius_mm: 1500}  # a 3 m circle further out
