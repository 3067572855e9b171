# A figure eight (lemniscate of Gerono) 4 m wide and 2 m tall, one lap in 40 s
# (peak speed 0.44 m/s at the crossing). Starts at the crossing heading +45 deg; the robot
# starts there at rest with P on the path (no initial_pose given).
# Schema: control/references.py (schema_version 1).
schema_version: 1
kind: figure_eight
name: figure-eight
center_m: [0.0, 0.0]
half_width_m: 2.0
period_s: 40.0
rotation_deg: 0.0
duration_s: 40.0
