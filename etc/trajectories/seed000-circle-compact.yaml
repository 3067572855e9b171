# The decimetre reading of seed 000's circle (model.md §6): R = 3.1 m, U = 0.3 m/s, from
# (0.5, 3.06, 225 deg) of G. Schema: control/references.py (schema_version 1).
schema_version: 1
kind: circle
name: seed000-circle-compact
center_m: [0.0, 0.0]
radius_m: 3.1
speed_m_s: 0.3
ccw: true
phase_from_initial_pose: true
duration_s: 60.0
initial_pose: {x_m: 0.5, y_m: 3.06, th_deg: 225.0, point: com}
