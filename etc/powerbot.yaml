# powerbot run: the documented default configuration (schema: control/config.py).
# Every key is optional; a key not listed here is an error (exit 2, robot untouched).
# Command-line flags override these values: URL -> link.url, --trajectory -> run.trajectory,
# --controller, --velocity-source, --duration -> run.duration_s, --period -> run.period_s,
# --log -> log.path, --force -> log.force, --lockstep -> sim.lockstep.
# Units are SI (m, s, rad) throughout.

schema_version: 1            # must be 1 for this release

link:
  url: null                  # device path, pty path or tcp://host:port; null = embedded sim
  baud: 9600                 # serial baud the handshake starts at (ARIA default 9600)
  connect_timeout_s: 10.0    # give up one connect attempt (SYNC..CONFIG) after this long
  link_timeout_s: 2.0        # no SIP for this long = link lost (then reconnect)
  keepalive_s: 0.5           # send PULSE/repeat a command at least this often (< 2 s watchdog)
  stale_stop_s: 0.5          # newest SIP older than this: command zero (brake) until SIPs return

reconnect:
  max_failures: 5            # consecutive failed reconnect attempts before exiting non-zero
  backoff_initial_s: 0.5     # wait before the first reconnect attempt
  backoff_max_s: 8.0         # the wait doubles per failure, capped here

run:
  trajectory: seed000-circle-compact # a preset name (any etc/trajectories/ file; `powerbot run --help` lists them) or FILE.yaml
  controller: linearizing    # linearizing | kanayama
  velocity_source: enn-sg    # enn-sg | enn | kalman | finite-difference | sip; enn-sg is
                             # seed 000's ENN with a Savitzky-Golay teacher (model.md §7.5
                             # under 1 mm pose noise); enn is the seed's exact observer
  duration_s: null           # stop after this long; null = the reference's own duration
  period_s: 0.1              # control period (0.1 s = the default SIP cycle)
  settle_s: 10.0             # summary rmse_track/max_track use ticks with t_ref >= settle_s
  stop_timeout_s: 5.0        # on exit, wait up to this long for the robot to stand still
                             # (SIP speeds ~0) before disabling the motors (they free-wheel)

controller:
  gains: auto                # auto: check the gains' closed-loop bandwidth against the
                             # robot's acceleration limits and the SIP rate at every start and
                             # scale every pole down by one factor if it is too fast (the
                             # ratios, so the damping, are kept; never up); seed: use the
                             # values below as they are (warn only); or FILE.yaml with
                             # kanayama: {kx, ky, kth} / linearizing: {kp, kv} (warn only).
                             # docs/robustness.md
  linearizing:               # seed 000, model.md §3
    kp: 3.0                  # outer-loop position gain (1/s^2)
    kv: 7.0                  # outer-loop velocity gain (1/s)
    param_error: 0.0         # relative error on every model parameter (0.1 = +10 %)
  kanayama:                  # seed 001 in SI, model.md §4.2
    kx: 0.27                 # 1/s
    ky: 30.0                 # 1/m^2
    kth: 6.0                 # 1/m
  latency:                   # control.latency: the command-to-response delay (docs/robustness.md)
    compensation: auto       # auto: identify it online from the SIPs and predict the state
                             # over it; fixed: predict over delay_s; off: no prediction (the
                             # delay is still identified and logged)
    delay_s: 0.0             # the delay for compensation: fixed (s)
    lead_periods: 0.5        # predict this many control periods beyond the delay (the
                             # zero-order hold acts on average half a period late)
    max_delay_s: 0.5         # largest delay the identification considers (s)
    min_delay_s: 0.02        # below this identified delay (s) auto predicts only the half-
                             # period lead, from the SIP's receipt (docs/robustness.md); 0:
                             # always over the delay and the SIP's age on the SIP grid

limits:                      # command limits; null = the robot's current CONFIG/params limit.
                             # Values above its absolute (CONFIG "Top") limits are lowered to
                             # them; the loop sends the result as SETV/SETRV/SETA/SETRA.
  v_max_m_s: null            # |v| (m/s)
  w_max_rad_s: null          # |w| (rad/s)
  accel_m_s2: null           # speed-up rate (m/s^2)
  decel_m_s2: null           # slow-down rate (m/s^2)
  rot_accel_rad_s2: null     # turn-rate speed-up (rad/s^2)
  rot_decel_rad_s2: null     # turn-rate slow-down (rad/s^2)
safety:                      # the safety supervisor, checked every tick before the controller
  policy: stop               # bumper contact or a stalled wheel: the robot is braked to rest
                             # and a `fault` record names the bits; then
                             #   stop: end the run (brake, ENABLE 0, CLOSE; exit code 6)
                             #   hold: keep braking, wait for the contact to clear and for
                             #         the operator's resume (SIGUSR1), then continue
                             # The robot's e-stop, motors disabled from the robot's side, a
                             # battery below battery_stop_v and divergence always stop (exit
                             # 6); the daemon never re-enables motors the robot turned off.
  bumpers: true              # false: ignore the bumper bits (a robot without bumpers)
  stalls: true               # false: ignore the wheels' stall bits
  battery_warn_v: null       # warn below this (V); null = the robot's CONFIG LowBattery
  battery_stop_v: null       # stop below this (V); null = 0.95 x the warning level
  battery_debounce_s: 1.0    # the battery must read below battery_stop_v this long to stop
  divergence_m: 0.5          # tracking error bound (m); null = no divergence guard
  divergence_s: 8.0          # ... stop when it is exceeded for longer than this (s); long
                             # enough for a start-up transient (a 1 m/s reference from rest)
sim:                         # the embedded simulated PowerBot (only when link.url is null)
  lockstep: false            # true: in-process on a virtual clock, as fast as the CPU allows
  truth_log: true            # write the simulator's ground truth beside the field log
  seed: 0                    # seed of the simulator's noise generators
  ready_timeout_s: 15.0      # how long to wait for the child `powerbot sim` to report its pty

log:
  path: powerbot.jsonl       # the JSON-lines field log (docs/log-format.md)
  force: false               # true: replace an existing log; false: refuse (exit 2)
  rotate_bytes: 0            # start a new part PATH.1, PATH.2 ... past this size; 0 = never
  packets: true              # record every rx/tx packet as hex (needed by `powerbot replay`)
  progress: true             # progress line on stderr (only when stderr is a TTY)
