# The reference set-up of dialcal (issue 2, acceptance 3): a 600 x 400 mm surface
# plate, a 100 mm gauge block standing on it (its 35 x 9 mm top face is parallel to the
# plate at the block's known length: this is what fixes scale), and two 300 x 300 mm
# angle-plate faces facing the robot. All placements are nominal (a few mm / 0.3 deg
# off in reality) and co-estimated. Robot base frame, mm.
name: plate_block_angles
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
constraints:
  - {type: parallel, faces: [plate, block_top], separation_mm: 100}
prior: {offset_mm: 5, tilt_deg: 0.5}
