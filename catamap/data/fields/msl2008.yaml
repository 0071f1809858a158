# RoboCup MSL field around 2008-2009, the source chapter's field (FIELD.md): 18 x 12 m,
# centre circle radius 2 m (outer edge), penalty area 2.25 x 6.5, goal area 0.75 x 3.5,
# goal width 2.0 m.  Penalty mark 3.0 m from the goal line (the older rule).
field: 1
name: msl2008
length_mm: 18000.0
width_mm: 12000.0
line_width_mm: 125.0
border_mm: 1000.0
rectangles:
  - {center_mm: [0, 0], outer_size_mm: [18000.0, 12000.0]}   # touch and goal lines
segments:
  - {from_mm: [0, -5937.5], to_mm: [0, 5937.5]}   # halfway line
  # penalty area +x: 2250 deep x 6500 wide to the outer line edges
  - {from_mm: [8937.5, -3187.5], to_mm: [6812.5, -3187.5]}
  - {from_mm: [6812.5, -3187.5], to_mm: [6812.5, 3187.5]}
  - {from_mm: [6812.5, 3187.5], to_mm: [8937.5, 3187.5]}
  # goal area +x: 750 deep x 3500 wide to the outer line edges
  - {from_mm: [8937.5, -1687.5], to_mm: [8312.5, -1687.5]}
  - {from_mm: [8312.5, -1687.5], to_mm: [8312.5, 1687.5]}
  - {from_mm: [8312.5, 1687.5], to_mm: [8937.5, 1687.5]}
  # penalty area -x: 2250 deep x 6500 wide to the outer line edges
  - {from_mm: [-8937.5, -3187.5], to_mm: [-6812.5, -3187.5]}
  - {from_mm: [-6812.5, -3187.5], to_mm: [-6812.5, 3187.5]}
  - {from_mm: [-6812.5, 3187.5], to_mm: [-8937.5, 3187.5]}
  # goal area -x: 750 deep x 3500 wide to the outer line edges
  - {from_mm: [-8937.5, -1687.5], to_mm: [-8312.5, -1687.5]}
  - {from_mm: [-8312.5, -1687.5], to_mm: [-8312.5, 1687.5]}
  - {from_mm: [-8312.5, 1687.5], to_mm: [-8937.5, 1687.5]}
circles:
  - {center_mm: [0, 0], outer_radius_mm: 2000.0}   # centre circle
arcs:   # corner arcs, radius 750 to the line centre, centred on the corner of the outer line's centre-line
  - {center_mm: [8937.5, 5937.5], radius_mm: 750.0, from_deg: 180, to_deg: 270}
  - {center_mm: [-8937.5, 5937.5], radius_mm: 750.0, from_deg: 270, to_deg: 360}
  - {center_mm: [-8937.5, -5937.5], radius_mm: 750.0, from_deg: 0, to_deg: 90}
  - {center_mm: [8937.5, -5937.5], radius_mm: 750.0, from_deg: 90, to_deg: 180}
marks:
  - {center_mm: [0, 0], diameter_mm: 150}   # centre mark
  - {center_mm: [6000.0, 0], diameter_mm: 150}   # penalty mark, 3000 mm from the goal line's outer edge
  - {center_mm: [-6000.0, 0], diameter_mm: 150}   # penalty mark, 3000 mm from the goal line's outer edge
goals:   # inner width 2000, height 1000, depth 600; posts 125 mm thick
  - {x_mm: 8937.5, y_mm: 0, width_mm: 2000.0, height_mm: 1000.0, depth_mm: 600.0, direction: 1, post_mm: 125.0}
  - {x_mm: -8937.5, y_mm: 0, width_mm: 2000.0, height_mm: 1000.0, depth_mm: 600.0, direction: -1, post_mm: 125.0}
