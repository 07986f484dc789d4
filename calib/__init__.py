"""dialcal.calib — the calibration core: pure numpy/scipy.

Kinematics (standard D-H, Hayati for parallel axes), the point-on-plane
measurement model with co-estimated gauge faces, identifiability analysis,
the Levenberg-Marquardt fit, metrics and result files. Inside this package
every quantity is SI (m, rad); files use mm and degrees (see ``calib.io``).
The design of record is ``docs/design.md``.
"""

__version__ = "0.1.0"
