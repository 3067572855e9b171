# Simulated PowerBot, recommended reading of seed 000 (docs: sim/model.py, model.md §1.4).
# Any PhysicalParams field may be set under `physical:`, any PlantConfig field under `plant:`;
# unknown keys are an error naming this file and the key.
description: default physics (r = 0.135 m, I_w = 0.0947 kg m^2), ARCOS-like wheel control
preset: default
physical: {}
plant:
  control_period_s: 0.01     # firmware wheel-control tick (torque held over it)
  physics_dt_s: 0.01         # RK4 step; bench_physics shows < 1e-6 m vs 1 ms over 60 s
  accel_m_s2: 0.3            # SETA default
  decel_m_s2: 0.6
  rot_accel_rad_s2: 1.74     # SETRA default
  rot_decel_rad_s2: 1.74
  max_vel_m_s: 2.0           # SETV default
  max_rot_vel_rad_s: 1.74    # SETRV default
  motor_torque_limit_nm: 2.0 # amplifier limit on |tau_m| (44.6 N m at the wheel)
  dist_conv_mm: 0.5813       # powerbot DistConvFactor
  back_emf_damping_nm_s: null  # voltage drive's back-EMF damping, wheel side (null = 3/s x h1)
