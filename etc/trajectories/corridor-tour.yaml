# A tour for etc/maps/corridor-rooms.map from its RobotHome (2.0, 6.25, 0 deg): east along the
# corridor, through the door at x = 10.5 m into the lower middle room, past the table.
# Waypoints are relative to the start pose (odometry 0 at the home). At most 0.6 m/s and
# 0.3 m/s^2; starts and ends at rest. Schema: control/references.py (schema_version 1).
schema_version: 1
kind: waypoints
name: corridor-tour
waypoints_m: [[0.0, 0.0], [8.5, 0.0], [8.5, -2.6], [11.0, -3.2]]
v_max_m_s: 0.6
a_max_m_s2: 0.3
blend_radius_m: 0.8
