"""The method: MetaComp's networks, losses, geometry, meta-learning steps, training, online adaptation, data readers,
sparsification, metrics and checkpoints.

What a user imports to run MetaComp on their own data. It imports nothing from :mod:`metacomp_lite.study` or
:mod:`metacomp_lite.reporting` (tests/test_layers.py).

- networks: :mod:`.nets` (CoarseNet, DepthNet, PoseNet), :mod:`.model` (the three together)
- self-supervision: :mod:`.geometry` (warping), :mod:`.losses` (L_f, L_c, L_{f+c}), :mod:`.sparsify`
- learning: :mod:`.meta` (``bml_step``, ``dml_step``), :mod:`.train`, :mod:`.augment`, :mod:`.distributed`
- adaptation and scoring: :mod:`.online` (``adapt_online``, ``evaluate``), :mod:`.metrics`, :mod:`.evaluation_io`
- data: :mod:`.data` (KITTI-DC, VKITTI2 and VOID readers, training triplets)
- files: :mod:`.checkpoint`, :mod:`.runs` (a training run's folder), :mod:`.atomic` (atomic writes)
- :mod:`.defaults`: the paper's hyper-parameters in one place; :mod:`.utils`: device, seeds, hashing
"""
