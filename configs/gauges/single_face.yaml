# The paper's set-up: one face of a gauge block, co-estimated. Plane residuals can reach
# the noise floor here while scale, theta1 and d1 stay unidentifiable (NOTES.md).
name: single_face
faces:
  - id: top
    normal: [0, 0, 1]
    point_mm: [1400, 0, 500]
    size_mm: [200, 150]
    u_axis: [1, 0, 0]
prior: {offset_mm: 5, tilt_deg: 0.5}
