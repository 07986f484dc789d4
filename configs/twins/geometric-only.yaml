# The truth differs from the nominal only geometrically: no repeatability scatter, no
# sag (gravity compensated, very stiff joints), no noise, no quantisation, no outliers,
# no drift. The oracle tests use it.
name: geometric-only
seed: 1
errors:
  sigma_length_mm: 1.0
  sigma_angle_deg: 0.1
  axis_misalignment_deg: 0.05
  tool_length_error_mm: 0.8
  gain_error_ppm: 0
  face_offset_mm: 3.0
  face_tilt_deg: 0.3
effects:
  repeatability_deg: 0.0
  compliance: false
  joint_stiffness_Nm_rad: [1.0e8, 1.0e8, 1.0e8, 1.0e7, 1.0e7, 1.0e7]
  noise_mm: 0.0
  resolution_mm: 0.0
  outlier_rate: 0.0
  outlier_mm: 0.0
  drift_mm_per_h: 0.0
physics:
  timestep_s: 0.0005
  # ASSUMED (not public for the JR680): link masses of an 80 kg-payload arm and the
  # reflected rotor inertia of its geared joints
  link_mass_kg: [300, 180, 120, 45, 20, 8]
  armature_kgm2: [60, 60, 30, 5, 5, 2]
