# Near a corner of the MSL 2023 field: the corner arc, the penalty area and
# a goal close by; walls and people fill much of the far view.
scene: 1
name: corner
calibration: reference
field: msl2023
pose: {x_mm: 9400, y_mm: 5600, heading_deg: -150}
seed: 3
