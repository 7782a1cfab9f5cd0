"""The pipeline: how a study becomes a DAG of content-addressed nodes and how each is computed.

:mod:`~posekit.pipeline.config` (the study config, with :mod:`~posekit.pipeline.learning`
and :mod:`~posekit.pipeline.groups` for its learners, experts and cell groups, read by
:mod:`~posekit.pipeline.loading`), :mod:`~posekit.pipeline.params` (each node's typed
parameters), :mod:`~posekit.pipeline.stages` (what each kind of node computes, and the
outputs it declares), :mod:`~posekit.pipeline.plan` (config to DAG),
:mod:`~posekit.pipeline.decide` (which nodes a run computes, and why),
:mod:`~posekit.pipeline.codeversion` (a stage's version, derived from the code it reaches,
through the index of names in :mod:`~posekit.pipeline.sourceindex`),
:mod:`~posekit.pipeline.execute` (computing one node), :mod:`~posekit.pipeline.store` (the
artifacts, their manifests and records) and :mod:`~posekit.pipeline.lock` (leases),
:mod:`~posekit.pipeline.progress` (training nodes' progress records),
:mod:`~posekit.pipeline.status` and :mod:`~posekit.pipeline.verify` (what a store holds, and
whether it is intact). The domain modules beside this package (keypoints, reward,
corruption, wrappers, training, evaluation, alignment) know nothing of it.
"""
