# RoboCup Middle-Size League field, rulebook 2023 (FIELD.md): 22 x 14 m, lines 125 mm.
# Dimensions to the OUTER edge of the lines; the loader insets rectangles and circles
# by half a line width; segments and arcs here are centre-lines.  Border 1.5 m (advised).
field: 1
name: msl2023
length_mm: 22000.0
width_mm: 14000.0
line_width_mm: 125.0
border_mm: 1500.0
rectangles:
  - {center_mm: [0, 0], outer_size_mm: [22000.0, 14000.0]}   # touch and goal lines
segments:
  - {from_mm: [0, -6937.5], to_mm: [0, 6937.5]}   # halfway line
  # penalty area +x: 2250 deep x 6900 wide to the outer line edges
  - {from_mm: [10937.5, -3387.5], to_mm: [8812.5, -3387.5]}
  - {from_mm: [8812.5, -3387.5], to_mm: [8812.5, 3387.5]}
  - {from_mm: [8812.5, 3387.5], to_mm: [10937.5, 3387.5]}
  # goal area +x: 750 deep x 3900 wide to the outer line edges
  - {from_mm: [10937.5, -1887.5], to_mm: [10312.5, -1887.5]}
  - {from_mm: [10312.5, -1887.5], to_mm: [10312.5, 1887.5]}
  - {from_mm: [10312.5, 1887.5], to_mm: [10937.5, 1887.5]}
  # penalty area -x: 2250 deep x 6900 wide to the outer line edges
  - {from_mm: [-10937.5, -3387.5], to_mm: [-8812.5, -3387.5]}
  - {from_mm: [-8812.5, -3387.5], to_mm: [-8812.5, 3387.5]}
  - {from_mm: [-8812.5, 3387.5], to_mm: [-10937.5, 3387.5]}
  # goal area -x: 750 deep x 3900 wide to the outer line edges
  - {from_mm: [-10937.5, -1887.5], to_mm: [-10312.5, -1887.5]}
  - {from_mm: [-10312.5, -1887.5], to_mm: [-10312.5, 1887.5]}
  - {from_mm: [-10312.5, 1887.5], to_mm: [-10937.5, 1887.5]}
circles:
  - {center_mm: [0, 0], outer_radius_mm: 2000.0}   # centre circle
arcs:   # corner arcs, radius 750 to the line centre, centred on the corner of the outer line's centre-line
  - {center_mm: [10937.5, 6937.5], radius_mm: 750.0, from_deg: 180, to_deg: 270}
  - {center_mm: [-10937.5, 6937.5], radius_mm: 750.0, from_deg: 270, to_deg: 360}
  - {center_mm: [-10937.5, -6937.5], radius_mm: 750.0, from_deg: 0, to_deg: 90}
  - {center_mm: [10937.5, -6937.5], radius_mm: 750.0, from_deg: 90, to_deg: 180}
marks:
  - {center_mm: [0, 0], diameter_mm: 150}   # centre mark
  - {center_mm: [7400.0, 0], diameter_mm: 150}   # penalty mark, 3600 mm from the goal line's outer edge
  - {center_mm: [-7400.0, 0], diameter_mm: 150}   # penalty mark, 3600 mm from the goal line's outer edge
goals:   # inner width 2400, height 1000, depth 600; posts 125 mm thick
  - {x_mm: 10937.5, y_mm: 0, width_mm: 2400.0, height_mm: 1000.0, depth_mm: 600.0, direction: 1, post_mm: 125.0}
  - {x_mm: -10937.5, y_mm: 0, width_mm: 2400.0, height_mm: 1000.0, depth_mm: 600.0, direction: -1, post_mm: 125.0}
