"""The pipeline: how a study becomes a DAG of content-addressed nodes and how each is computed.

:mod:`~posekit.pipeline.config` (the study config), :mod:`~posekit.pipeline.params` (each
node's typed parameters), :mod:`~posekit.pipeline.stages` (what each kind of node computes,
and the outputs it declares), :mod:`~posekit.pipeline.plan` (config to DAG),
:mod:`~posekit.pipeline.codeversion` (a stage's version, derived from the code it reaches),
:mod:`~posekit.pipeline.store` (the artifacts, their manifests and leases),
:mod:`~posekit.pipeline.status` and :mod:`~posekit.pipeline.verify` (what a store holds, and
whether it is intact). The domain modules beside this package (keypoints, reward,
corruption, wrappers, training, evaluation, alignment) know nothing of it.
"""
