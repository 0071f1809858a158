# A robot knocked out of alignment (catamap/data/knocked.yaml: CCD offset,
# 2 degrees of sensor tilt, 1 degree of ground tilt, mirror-axis offset),
# slightly off the centre spot, turned 30 degrees, with a notched front.
scene: 1
name: knocked
calibration: knocked
field: msl2023
pose: {x_mm: 600, y_mm: -400, heading_deg: 30}
seed: 2
robot: {front: notch, front_size_mm: 200, notch_depth_mm: 90}
posts: {angles_deg: [50, 170, 290]}
