# 6 x 4 m lab field like the NuBot lab's (data README: centre circle radius 0.6 m).
# Not a rulebook field: the penalty area (0.75 x 2.2 m), goal area (0.25 x 1.2 m),
# penalty mark (1.0 m) and goal (1.0 m wide, 0.6 m high, 0.4 m deep, 50 mm posts)
# are the MSL-2008 sizes scaled by 1/3 (18 x 12 m -> 6 x 4 m), rounded; no corner arcs.
# Lines are 50 mm tape, as on the lab fields in the real images.
field: 1
name: lab6x4
length_mm: 6000.0
width_mm: 4000.0
line_width_mm: 50.0
border_mm: 500.0
rectangles:
  - {center_mm: [0, 0], outer_size_mm: [6000.0, 4000.0]}   # touch and goal lines
segments:
  - {from_mm: [0, -1975.0], to_mm: [0, 1975.0]}   # halfway line
  # penalty area +x: 750 deep x 2200 wide to the outer line edges
  - {from_mm: [2975.0, -1075.0], to_mm: [2275.0, -1075.0]}
  - {from_mm: [2275.0, -1075.0], to_mm: [2275.0, 1075.0]}
  - {from_mm: [2275.0, 1075.0], to_mm: [2975.0, 1075.0]}
  # goal area +x: 250 deep x 1200 wide to the outer line edges
  - {from_mm: [2975.0, -575.0], to_mm: [2775.0, -575.0]}
  - {from_mm: [2775.0, -575.0], to_mm: [2775.0, 575.0]}
  - {from_mm: [2775.0, 575.0], to_mm: [2975.0, 575.0]}
  # penalty area -x: 750 deep x 2200 wide to the outer line edges
  - {from_mm: [-2975.0, -1075.0], to_mm: [-2275.0, -1075.0]}
  - {from_mm: [-2275.0, -1075.0], to_mm: [-2275.0, 1075.0]}
  - {from_mm: [-2275.0, 1075.0], to_mm: [-2975.0, 1075.0]}
  # goal area -x: 250 deep x 1200 wide to the outer line edges
  - {from_mm: [-2975.0, -575.0], to_mm: [-2775.0, -575.0]}
  - {from_mm: [-2775.0, -575.0], to_mm: [-2775.0, 575.0]}
  - {from_mm: [-2775.0, 575.0], to_mm: [-2975.0, 575.0]}
circles:
  - {center_mm: [0, 0], outer_radius_mm: 600.0}   # centre circle
marks:
  - {center_mm: [0, 0], diameter_mm: 150}   # centre mark
  - {center_mm: [2000.0, 0], diameter_mm: 150}   # penalty mark, 1000 mm from the goal line's outer edge
  - {center_mm: [-2000.0, 0], diameter_mm: 150}   # penalty mark, 1000 mm from the goal line's outer edge
goals:   # inner width 1000, height 600, depth 400; posts 50 mm thick
  - {x_mm: 2975.0, y_mm: 0, width_mm: 1000.0, height_mm: 600.0, depth_mm: 400.0, direction: 1, post_mm: 50.0}
  - {x_mm: -2975.0, y_mm: 0, width_mm: 1000.0, height_mm: 600.0, depth_mm: 400.0, direction: -1, post_mm: 50.0}
