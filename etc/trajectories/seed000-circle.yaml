# Seed 000's circle (model.md §6): centre 0, R = 31 m, U = 1 m/s, counter-clockwise, the
# reference starting at the robot's polar angle atan2(30.6, 5) = 80.72 deg.
# Schema: control/references.py (schema_version 1). Initial pose of G (point: com).
schema_version: 1
kind: circle
name: seed000-circle
center_m: [0.0, 0.0]
radius_m: 31.0
speed_m_s: 1.0
ccw: true
phase_from_initial_pose: true
duration_s: 60.0
initial_pose: {x_m: 5.0, y_m: 30.6, th_deg: 225.0, point: com}
