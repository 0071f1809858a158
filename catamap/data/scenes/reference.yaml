# The reference robot (MODEL.md) standing on the centre circle of an MSL 2023
# field, facing the +x goal, in good light.
scene: 1
name: reference
calibration: reference
field: msl2023
pose: {x_mm: 0, y_mm: 0, heading_deg: 0}
seed: 1
