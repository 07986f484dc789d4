# Three stations (issue 12 study, not the twin's default): the two of two_stations.yaml
# and a third 600 x 400 mm surface plate with its own 100 mm gauge block, close in front
# of the robot (x = 700 mm; its top above station 1's), so that the forearm reaches
# steeply down to it. What the user must own and place, on top of two_stations.yaml:
#   - station 3: a 600 x 400 mm surface plate, its top 550 mm above the robot's base
#     plane, centred 700 mm in front of the base (x = 700 mm, y = 0), long side along x;
#     a 100 mm gauge block standing at its centre. Its stand must stay within the
#     plate's footprint (the planner keeps the arm clear of the plate and the block, not
#     of the stand: seeds 1-5 passed >= 15 mm from a column under either raised plate).
# All placements are nominal and co-estimated, as in two_stations.yaml.
# Why: the predicted workspace error of an 80-touch program (2 um per touch, the rig's
# workspace box, the twin's robot file: c2, c3 estimated) falls from 0.053 to 0.037 mm
# (seeds 1-3; the designs touch the third block 0-1 times in seeds 1-5); on the default
# twin the main job's physical workspace error, seeds 1-5, has a median of 0.044 mm
# against 0.067 mm with two stations, cell time 307-332 s (seeds 1-18 of an earlier
# build: 0.054 against 0.0725 mm, 12 of 18 seeds better). Other placements with the
# same predicted figure (at y = -300 mm, or with its top at z = 400 mm), seeds 1-9,
# gained only 5-15 % in the RMS over the seeds, and on the median one was worse (0.065
# and 0.057 against 0.060 mm), so part of that is the draw (docs/design.md section 10,
# "A third station").
# To use it: set twin.gauge in a copy of configs/rigs/twin.yaml.
name: three_stations
faces:
  - id: plate
    normal: [0, 0, 1]
    point_mm: [1400, 0, 400]
    size_mm: [600, 400]
    u_axis: [1, 0, 0]
  - id: block_top
    normal: [0, 0, 1]
    point_mm: [1400, 0, 500]
    size_mm: [35, 9]
    u_axis: [1, 0, 0]
  - id: angle_a
    normal: [-0.906308, 0.422618, 0]     # 25 deg about z from -x
    point_mm: [1700, -250, 600]
    size_mm: [300, 300]
  - id: angle_b
    normal: [-0.906308, -0.422618, 0]
    point_mm: [1700, 250, 600]
    size_mm: [300, 300]
  - id: plate_hi
    normal: [0, 0, 1]
    point_mm: [1000, -900, 1000]
    size_mm: [600, 400]
    u_axis: [1, 0, 0]
  - id: block_top_hi
    normal: [0, 0, 1]
    point_mm: [1000, -900, 1100]
    size_mm: [35, 9]
    u_axis: [1, 0, 0]
  - id: plate_lo
    normal: [0, 0, 1]
    point_mm: [700, 0, 550]
    size_mm: [600, 400]
    u_axis: [1, 0, 0]
  - id: block_top_lo
    normal: [0, 0, 1]
    point_mm: [700, 0, 650]
    size_mm: [35, 9]
    u_axis: [1, 0, 0]
constraints:
  - {type: parallel, faces: [plate, block_top], separation_mm: 100}
  - {type: parallel, faces: [plate_hi, block_top_hi], separation_mm: 100}
  - {type: parallel, faces: [plate_lo, block_top_lo], separation_mm: 100}
prior: {offset_mm: 5, tilt_deg: 0.5}
