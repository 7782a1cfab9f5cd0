"""posekit: how pose-estimation errors in keypoints corrupt dense imitation rewards.

The domain library. It knows nothing of Prefect: ``tasks/`` and ``flows/`` wire it into a DAG.
"""

__version__ = "0.1.0"
