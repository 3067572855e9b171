# A 3 m square through waypoints, corners blended with 0.5 m arcs, at most 0.4 m/s and
# 0.3 m/s^2; starts and ends at rest. Schema: control/references.py (schema_version 1).
schema_version: 1
kind: waypoints
name: waypoints-square
waypoints_m: [[0.0, 0.0], [3.0, 0.0], [3.0, 3.0], [0.0, 3.0], [0.0, 0.0]]
v_max_m_s: 0.4
a_max_m_s2: 0.3
blend_radius_m: 0.5
