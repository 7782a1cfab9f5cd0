"""A real pose estimator on rendered bodies, and its errors against the simulator's truth.

MediaPipe Pose runs on posekit's offscreen renders (:mod:`posekit.render`); its 33 landmarks
are mapped to each env's keypoint bodies by one declared table
(:mod:`posekit.detector.landmarks`), back-projected onto the body's plane into root-relative
x-z metres (:mod:`posekit.detector.geometry`), matched to the true keypoints of the rendered
state (:mod:`posekit.detector.detection`) and summarised as bias, jitter, autocorrelation,
missing bursts, confidence and left-right swaps (:mod:`posekit.detector.measure`).
docs/detector.md has the table, the plane and the measured numbers.

MediaPipe is an optional extra (``pip install 'posekit[detector]'``): nothing in posekit imports
it until a :class:`~posekit.detector.estimator.PoseEstimator` is made, and importing this
package does not import it either.
"""

from posekit.detector.detection import Detections, detect, match
from posekit.detector.estimator import MODES, PoseEstimator, PoseLandmarks
from posekit.detector.geometry import PLANES, backproject, backproject_keypoints, true_keypoints
from posekit.detector.landmarks import LANDMARK_NAMES, landmark_table
from posekit.detector.measure import ErrorTables, detection_summary, measure_errors

__all__ = [
    "Detections",
    "detect",
    "match",
    "MODES",
    "PoseEstimator",
    "PoseLandmarks",
    "PLANES",
    "backproject",
    "backproject_keypoints",
    "true_keypoints",
    "LANDMARK_NAMES",
    "landmark_table",
    "ErrorTables",
    "detection_summary",
    "measure_errors",
]
