# The real serial and CANopen drivers against the wire-level emulators (pty indicator,
# CANopen controller on a python-can virtual bus). With emulate: true, dialcal starts
# the emulators itself and points the drivers at them (the port below is replaced).
name: emulated
emulate: true
indicator:
  driver: serial-mitutoyo
  port: emulated        # replaced by the emulator's pty path
  mode: request
robot:
  driver: canopen
  interface: virtual
  channel: dialcal-emulated
  node_id: 1
  heartbeat_ms: 100
  counts_per_rev: [1048576, 1048576, 1048576, 1048576, 1048576, 1048576]
limits:                 # ASSUMED for the JR680 (see configs/robots/hsr_jr680.yaml)
  joint_limits_deg: [[-170, 170], [-120, 90], [-90, 220], [-180, 180], [-125, 125], [-360, 360]]
  speed_deg_s: [30, 30, 30, 60, 60, 90]      # calibration speeds, well below the arm's
  accel_deg_s2: [100, 100, 100, 200, 200, 300]
  # the flange and the stylus ball stay in this box (base frame, nominal model):
  # above the table (plate top at z = 400 mm; the approach line ends 12 mm past it)
  workspace_mm: {min: [300, -1200, 370], max: [2600, 1200, 2600]}
