# The 6 x 4 m lab field (lab6x4) with the robot at mid-field: the whole
# field, both goals and a cluttered lab around it are in view, like the
# NuBot images in ../shared/data/real.
scene: 1
name: lab
calibration: reference
field: lab6x4
pose: {x_mm: 0, y_mm: 0, heading_deg: 90}
seed: 4
carpet: {rgb: [30, 112, 82], texture: 0.14}
surroundings: {wall_gap_mm: 900, people: 14, furniture: 22}
vignetting: 0.5
