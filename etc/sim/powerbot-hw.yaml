# Default physics with the hardware-like half track from ARIA's DiffConvFactor 0.00373 mm^-1
# (b = 0.268 m, model.md §1.1), and a 1 % odometry calibration error for drift studies.
description: hardware-like track (b = 0.268 m) with a small odometry calibration error
preset: default
physical:
  half_track_m: 0.268
plant:
  odometry_radius_scale: 1.01
  odometry_track_scale: 0.99
