# rl-supervisor configuration (install as /etc/rl-supervisor/config.yaml).
# Every key is optional; the value shown is the default unless marked "example".
# Units are in the key names: _m metres, _s seconds, _mps m/s, _hz hertz.

link:
  # How to reach the autopilot. Through mavlink-router (see deploy/install.sh) the daemon connects to the
  # router's local UDP endpoint; directly wired it would be the serial port, e.g. /dev/ttyAMA0:921600.
  # udpout takes datagrams from that HOST:PORT only; udpin answers nobody until the autopilot's HEARTBEAT
  # (target_system/target_component) arrives, then pins its sender and drops other senders' datagrams.
  url: udpout:127.0.0.1:14550       # default udpout:127.0.0.1:14550
  sysid: 1                          # our system id (a companion shares the autopilot's)
  target_system: 1
  target_component: 1
  heartbeat_timeout_s: 3.0          # no autopilot HEARTBEAT for this long = link lost
  reconnect_after_s: 5.0            # silence after which the transport is reopened (udpin: and may re-pin)
  reconnect_max_backoff_s: 5.0
  signing_key_file: null            # e.g. /etc/rl-supervisor/signing.key (mode 0600): unsigned packets refused
  telemetry_rate_hz: 20.0           # LOCAL_POSITION_NED, ATTITUDE, POSITION_TARGET_LOCAL_NED (SET_MESSAGE_INTERVAL)

policy:
  path: null                        # e.g. /usr/share/rl-supervisor/policies/td3_v2.npz, the best shipped (install.sh puts them there)
                                    # td3_v2_octa.npz: trained for Copter's default gains (SITL's 3 kg octa)
  # the contract comes from the policy file; a key set here pins it (a file that differs is refused, naming it)
  # bounding_box_m: 20.0            # longest leg (m) the policy was trained for
  # scaling_factor: 0.015           # the shipped PPO policies' (max offset 0.3 m); evolved.npz, td3.npz, td3_v2.npz and the paper's: 0.12
  # steps_u: 31                     # setpoint period = steps_u * 0.01 s (3.2 Hz)
  gain_mismatch: warn               # warn | refuse, when autopilot gains differ from the trained ones
  gain_tolerance: 0.01              # relative

flight:
  takeoff: false                    # arm and take off in GUIDED when landed
  takeoff_alt_m: 10.0
  end_action: hold                  # hold (GUIDED, last waypoint) | brake | loiter (needs a pilot: follows the
                                    #   throttle stick) | land | rtl (a mission ending in LAND/RTL does that)
  on_link_return: brake             # brake | loiter: asked for when a lost link returns; never resumes
  abort_mode: brake                 # brake | loiter
  on_corridor_breach: brake         # brake | loiter
  on_authority_lost: land           # land | brake | hold | rtl: the wind needs more lean than ANGLE_MAX leaves
  authority_lean_fraction: 0.9      # of the autopilot's ANGLE_MAX: the lean counted as at the limit
  authority_window_s: 3.0           # autopilot s at the limit, without progress or recovery, before stopping
  authority_min_progress_mps: 0.1   # mean speed toward the leg's target below which there is no progress
  authority_recover_s: 5.0          # longer than this to accelerate back to that speed = not recovering
  corridor_half_width_m: null       # null = the legs' own (half the bounding box)
  acceptance_radius_m: null         # null = the mission's (0.635 m by default)
  max_offset_rate_mps: 30.0         # guard: fastest change of the policy offset (30 never binds at f_RL 3.2 Hz)
  telemetry_timeout_s: 0.5          # position/attitude older than this = link lost
  command_timeout_s: 0.5            # per COMMAND_ACK
  command_retries: 3
  preflight_timeout_s: 15.0
  takeoff_timeout_s: 60.0
  hold_yaw: true                    # send the start yaw with every setpoint (type_mask 0x09F8)
  leg_timeout_s: 120.0

control:
  socket: /run/rl-supervisor/control.sock

log:
  flight_dir: /var/lib/rl-supervisor/flights
  level: info                       # debug | info | warning | error
  telemetry_every: 1                # log every n-th LOCAL_POSITION_NED
  keep_flights: 100                 # flight logs kept (~7 MB per 20 min flight); 0 keeps all
