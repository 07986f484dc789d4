# TRUE face planes n . x = offset (base frame); for evaluation only
plate:
  normal:
  - 0.003386089151
  - 0.003471750873
  - 0.999988240604
  offset_mm: 403.193801938
angle_a:
  normal:
  - -0.909920595429
  - 0.414781558434
  - -0.000876810368
  offset_mm: -1650.759445796
angle_b:
  normal:
  - -0.908999251199
  - -0.416782394616
  - -0.003577269679
  offset_mm: -1651.856818538
block_top:
  normal:
  - 0.003386089151
  - 0.003471750873
  - 0.999988240604
  offset_mm: 503.193801938
