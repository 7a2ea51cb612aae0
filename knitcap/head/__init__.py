"""Head perception (paper §III): one depth cloud to the head ellipsoid.

cloud_io (read clouds) -> segment (a) -> symmetry (b) -> tilt (c) -> heuristics (d) -> refine (e),
chained by :func:`knitcap.head.pipeline.fit_head`; ``model`` holds the HeadModel and its file;
``camera``, ``mannequin`` and ``scene`` make test frames with a known ground truth; ``plot`` draws
Figs. 2, 4 and 7. See docs/head-model.md.
"""
