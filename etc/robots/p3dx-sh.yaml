# Robot parameters for subclass "p3dx-sh" (Pioneer 3-DX, SH controller).
# Our own file; every value is taken from spec arcos-protocol.md §7 (ARIA params/p3dx-sh.p and
# ArRobotP3DXSH, as tabulated there). Units are in the key names.
subclass: p3dx-sh               # §7 (SYNC2 subclass that selects this file, §4.2 step 4)
robot_class: Pioneer            # §7 Class
angle_conv_rad: 0.00153         # §7 AngleConvFactor: the .p file value (built-in 0.001534)
dist_conv_mm: 1.0               # §7 DistConvFactor, mm per XPOS/YPOS count
vel_conv: 1.0                   # §7 VelConvFactor
range_conv: 1.0                 # §7 RangeConvFactor
diff_conv: 0.0056               # §7 DiffConvFactor: w = (R - L)/2 * DiffConv rad/s
vel2_divisor: 20                # §7 Vel2Divisor, mm/s per VEL2 byte unit
gyro_scaler: 1.626              # §7 GyroScaler
robot_radius_mm: 250            # §7 RobotRadius
robot_diagonal_mm: 120          # §7 RobotDiagonal
robot_width_mm: 425             # §7 RobotWidth
robot_length_mm: 511            # §7 RobotLength
robot_length_front_mm: 210      # §7 RobotLengthFront
robot_length_rear_mm: 301       # §7 RobotLengthRear
holonomic: true                 # §7 Holonomic (turns in place)
max_vel_mm_s: 2200              # §7 MaxVelocity (absolute)
max_rot_vel_deg_s: 500          # §7 MaxRVelocity (absolute)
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
front_bumpers: false            # §7 Front bumpers: no
num_front_bumpers: 5            # §7 gives no count for p3dx-sh; p3dx value assumed
rear_bumpers: false             # §7 Rear bumpers: no
num_rear_bumpers: 5             # §7 gives no count for p3dx-sh; p3dx value assumed
sonar_num: 16                   # §7 SonarNum
sonar_units:                    # §7 P3-DX sonar: [n, x mm, y mm, heading deg]
  - [0, 69, 136, 90]            # §7
  - [1, 114, 119, 50]           # §7
  - [2, 148, 78, 30]            # §7
  - [3, 166, 27, 10]            # §7
  - [4, 166, -27, -10]          # §7
  - [5, 148, -78, -30]          # §7
  - [6, 114, -119, -50]         # §7
  - [7, 69, -136, -90]          # §7
  - [8, -157, -136, -90]        # §7
  - [9, -203, -119, -130]       # §7
  - [10, -237, -78, -150]       # §7
  - [11, -255, -27, -170]       # §7
  - [12, -255, 27, 170]         # §7
  - [13, -237, 78, 150]         # §7
  - [14, -203, 119, 130]        # §7
  - [15, -157, 136, 90]         # §7
laser:                          # §7 Laser (first)
  type: lms2xx                  # §7
  port: COM3                    # §7
  x_mm: 21                      # §7
  flipped: false                # §7 does not say flipped for p3dx
  power_controlled: false       # §7 does not say power-controlled for p3dx
  auto_connect: true            # §7
