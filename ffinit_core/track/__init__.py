"""Tracking after an initialization: a fixed-lag visual-inertial odometry (issue 12, DESIGN §7).

The paper counts a window as initialized only when the VINS started from the estimate
tracks the rest of the 10 s window with a position ATE below 0.5 m. This package is that
VINS and its scoring; it has no UI imports (layer 10, above the session, below eval).

- ``records``: plain data in and out (``TrackStart``, ``SensorData``, ``TrackResult``,
  ``TrackOutcome``);
- ``start``: a ``TrackStart`` from an ``InitResult`` (or from the ground truth, for tests
  and benchmarks);
- ``inputs``: a sequence's images on the model grid and its IMU as ``SensorData``;
- ``triangulation``, ``smoother`` (the gtsam graph, its prior inflated as OpenVINS's),
  ``gate`` (the χ² gate on landmark observations and the covariance it gates with),
  ``solver`` (the fixed-lag smoother, QR where gtsam's Cholesky misreads the system),
  ``failures`` (track.diverged / track.lost / track.ate), ``vio`` (the loop over the camera
  frames);
- ``metrics``: the 4-DoF alignment, Win. ATE and Traj. ATE;
- ``evaluate``: track one initialization and score it against the truth
  (``track_initialization``), what ``ffinit-eval``, ``ffinit-run --track`` and the debugger call.
"""
