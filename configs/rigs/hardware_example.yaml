# A real cell: a Mitutoyo-style indicator on a USB-serial adapter and the controller on
# SocketCAN. Adjust ports, node id and encoder resolution to your installation.
name: hardware_example
indicator:
  driver: serial-mitutoyo
  port: /dev/ttyUSB0
  mode: request
robot:
  driver: canopen
  interface: socketcan
  channel: can0
  node_id: 1              # 1..127
  bitrate: 1000000        # bit/s, one of CiA 301's rates (10k to 1M)
  heartbeat_ms: 100       # the controller's 0x1017 period, 1..65535 ms
  counts_per_rev: [1048576, 1048576, 1048576, 1048576, 1048576, 1048576]
limits:
  joint_limits_deg: [[-170, 170], [-120, 90], [-90, 220], [-180, 180], [-125, 125], [-360, 360]]
  speed_deg_s: [30, 30, 30, 60, 60, 90]
  accel_deg_s2: [100, 100, 100, 200, 200, 300]
  # the flange and the stylus ball stay in this box (base frame, nominal model):
  # above the table (plate top at z = 400 mm; the approach line ends 12 mm past it)
  workspace_mm: {min: [300, -1200, 370], max: [2600, 1200, 2600]}
