# TRUTH of a synthetic data set (seed 1); for evaluation only.
name: hsr_jr680
convention: standard_dh
parallel_axes: auto
joints:
- alpha_deg: -90.130315723
  a_mm: 250.180467076
  d_mm: 654.321618144
  theta_deg: 0.034558419
- alpha_deg: 0.03645724
  a_mm: 900.902348104
  d_mm: 0.0
  theta_deg: -89.955362543
  beta_deg: 0.05
- alpha_deg: 89.983709005
  a_mm: -206.880944087
  d_mm: 0.546712987
  theta_deg: 180.002842224
- alpha_deg: -90.078190846
  a_mm: -0.292456751
  d_mm: 1030.415062107
  theta_deg: 0.059884621
- alpha_deg: 90.100672432
  a_mm: 1.294063814
  d_mm: -0.275602905
  theta_deg: 90.000814218
- alpha_deg: 0.0213643
  a_mm: -0.422190412
  d_mm: 200.425227908
  theta_deg: -0.188901325
tool:
  length_mm: 119.622394993
  offset_x_mm: 2.117838755
  offset_y_mm: -1.112020763
  ball_radius_mm: 1.0
  gain_error_ppm: 204.277161
  range_mm:
  - -0.1
  - 12.7
joint_limits_deg:
- - -170.0
  - 170.0
- - -120.0
  - 90.0
- - -90.0
  - 220.0
- - -180.0
  - 180.0
- - -125.0
  - 125.0
- - -360.0
  - 360.0
