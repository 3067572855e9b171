# Seed 000's numbers taken literally (model.md §1.4): r = 0.27 m, J_r = 0.04 kg m^2 at the
# rotor (I_w = 20.11 kg m^2 per wheel, effective mass ~0.7 t). For comparison runs only.
description: seed-literal physics (r = 0.27 m, I_w = 20.11 kg m^2)
preset: seed-literal
physical: {}
plant:
  motor_torque_limit_nm: 20.0   # the literal inertia needs ~10x the torque to follow SETA
