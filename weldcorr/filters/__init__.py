"""Point-cloud filters of the pose core, each a small function on ``(N, 3)`` arrays (metres).

Run in this order by ``weldcorr.pipeline``: ``edges`` (flying pixels, on the organized median
frame in camera coordinates, before it is flattened), ``roi`` (crop to the part's nominal box, for
speed), ``plane`` (remove the supporting plane), ``voxel``, ``outliers``, ``mls`` (smoothing),
``clusters`` (keep what touches the part). Each stage is switched and tuned by its section of
``weldcorr.config.pipeline.FiltersConfig``.
"""
