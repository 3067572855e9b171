# Seed 000's straight line (model.md §6): the 45 deg line through the origin at U = 0.3 m/s.
# Schema: see the comment block "YAML" in control/references.py (schema_version 1).
# The initial pose is that of the mass centre G (point: com); the axle starts d = 0.0717 m
# behind it, at (0, -0.0717), and the look-ahead point P at (0, 0.3583).
schema_version: 1
kind: line
name: seed000-line
start_m: [0.0, 0.0]
heading_deg: 45.0
speed_m_s: 0.3
duration_s: 20.0
initial_pose: {x_m: 0.0, y_m: 0.0, th_deg: 90.0, point: com}
