# What a real JR680 cell would plausibly show (ASSUMED values, see comments).
name: default
seed: 1
errors:                       # the TRUE robot = nominal + these (drawn with the seed)
  sigma_length_mm: 1.0        # D-H lengths
  sigma_angle_deg: 0.1        # D-H angles
  axis_misalignment_deg: 0.05 # beta on the Hayati joint (axes 2-3 not quite parallel)
  tool_length_error_mm: 0.8   # indicator length vs its nominal
  gain_error_ppm: 100         # indicator span error
  face_offset_mm: 3.0         # fixture placement
  face_tilt_deg: 0.3
effects:
  repeatability_deg: 0.0001   # joint scatter at each stop (~3 um at 2 m)
  compliance: true            # joints are springs: the arm sags with pose
  joint_stiffness_Nm_rad: [2.0e7, 2.0e7, 1.0e7, 2.0e6, 2.0e6, 1.0e6]
  noise_mm: 0.001             # indicator noise (1 sigma)
  resolution_mm: 0.001        # quantisation of the display
  outlier_rate: 0.002         # probability of a gross reading error per reading
  outlier_mm: 0.05
  drift_mm_per_h: 0.0         # slow thermal drift of the stylus length
physics:
  timestep_s: 0.0005
  # ASSUMED (not public for the JR680): link masses of an 80 kg-payload arm and the
  # reflected rotor inertia of its geared joints
  link_mass_kg: [300, 180, 120, 45, 20, 8]
  armature_kgm2: [60, 60, 30, 5, 5, 2]
