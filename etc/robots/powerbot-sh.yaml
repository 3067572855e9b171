# Robot parameters for subclass "powerbot-sh" (PowerBot with the SH controller).
# Our own file; every value is taken from spec arcos-protocol.md §7 (ARIA params/powerbot-sh.p
# and ArRobotPowerBotSH, as tabulated there). Units are in the key names.
subclass: powerbot-sh           # §7 (SYNC2 subclass that selects this file, §4.2 step 4)
robot_class: Pioneer            # §7 Class
angle_conv_rad: 0.00153         # §7 AngleConvFactor: the .p file value (built-in 0.001534)
dist_conv_mm: 1.0               # §7 DistConvFactor, mm per XPOS/YPOS count
vel_conv: 1.0                   # §7 VelConvFactor
range_conv: 1.0                 # §7 RangeConvFactor
diff_conv: 0.00373              # §7 DiffConvFactor: w = (R - L)/2 * DiffConv rad/s
vel2_divisor: 20                # §7 Vel2Divisor, mm/s per VEL2 byte unit
gyro_scaler: 1.626              # §7 GyroScaler
robot_radius_mm: 550            # §7 RobotRadius
robot_diagonal_mm: 240          # §7 RobotDiagonal
robot_width_mm: 680             # §7 RobotWidth
robot_length_mm: 911            # §7 RobotLength
robot_length_front_mm: 369      # §7 RobotLengthFront
robot_length_rear_mm: 542       # §7 RobotLengthRear
holonomic: true                 # §7 Holonomic (turns in place)
max_vel_mm_s: 2000              # §7 MaxVelocity (absolute)
max_rot_vel_deg_s: 360          # §7 MaxRVelocity (absolute)
trans_vel_max_mm_s: 0           # §7 TransVelMax: 0 = use firmware/CONFIG
rot_vel_max_deg_s: 0            # §7 RotVelMax: 0 = use firmware/CONFIG
trans_accel_mm_s2: 0            # §7 accels: 0 = use firmware/CONFIG
trans_decel_mm_s2: 0            # §7
rot_accel_deg_s2: 0             # §7
rot_decel_deg_s2: 0             # §7
has_move_command: true          # §7 HasMoveCommand
request_io_packets: false       # §7 RequestIOPackets
request_encoder_packets: false  # §7 RequestEncoderPackets
baud: 9600                      # §7 closing note / §4.2 step 0: ARIA's default serial baud
switch_to_baud: 38400           # §7 SwitchToBaudRate
front_bumpers: true             # §7 Front bumpers: yes
num_front_bumpers: 7            # §7 7 front segments
rear_bumpers: true              # §7 Rear bumpers: yes
num_rear_bumpers: 5             # §7 5 rear segments
sonar_num: 32                   # §7 SonarNum 32 (0-31)
sonar_units:                    # §7 PowerBot sonar layout: [n, x mm, y mm, heading deg]
  - [0, 152, 278, 90]           # §7
  - [1, 200, 267, 65]           # §7
  - [2, 241, 238, 45]           # §7
  - [3, 274, 200, 35]           # §7
  - [4, 300, 153, 25]           # §7
  - [5, 320, 96, 15]            # §7
  - [6, 332, 33, 5]             # §7
  - [7, 0, 0, -180]             # §7 placeholder
  - [8, 332, -33, -5]           # §7
  - [9, 320, -96, -15]          # §7
  - [10, 300, -153, -25]        # §7
  - [11, 274, -200, -35]        # §7
  - [12, 241, -238, -45]        # §7
  - [13, 200, -267, -65]        # §7
  - [14, 152, -278, -90]        # §7
  - [15, 0, 0, -180]            # §7 placeholder
  - [16, -298, -278, -90]       # §7
  - [17, -347, -267, -115]      # §7
  - [18, -388, -238, -135]      # §7
  - [19, -420, -200, -145]      # §7
  - [20, -447, -153, -155]      # §7
  - [21, -467, -96, -165]       # §7
  - [22, -478, -33, -175]       # §7
  - [23, 0, 0, -180]            # §7 placeholder
  - [24, -478, 33, 175]         # §7
  - [25, -467, 96, 165]         # §7
  - [26, -447, 153, 155]        # §7
  - [27, -420, 200, 145]        # §7
  - [28, -388, 238, 135]        # §7
  - [29, -347, 267, 115]        # §7
  - [30, -298, 278, 90]         # §7
  - [31, 0, 0, -180]            # §7 powerbot-sh adds 31 placeholder
laser:                          # §7 Laser (first)
  type: lms2xx                  # §7
  port: COM2                    # §7
  x_mm: 251                     # §7
  flipped: true                 # §7
  power_controlled: true        # §7
  auto_connect: true            # §7: "same but AutoConnect true"
