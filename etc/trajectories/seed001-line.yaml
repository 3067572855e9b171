# Seed 001's straight run (model.md §4.5): 5 m along +x at 0.31415 m/s (80 pulses/s of a
# 10 cm wheel), i.e. 15.916 s, from the axle pose (0, 0, 0).
# Schema: control/references.py (schema_version 1).
schema_version: 1
kind: line
name: seed001-line
start_m: [0.0, 0.0]
heading_deg: 0.0
speed_m_s: 0.31415
duration_s: 15.915963711602738
initial_pose: {x_m: 0.0, y_m: 0.0, th_deg: 0.0, point: axle}
