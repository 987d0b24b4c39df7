"""Designs of experiments over the crane's input space, datasets, PCA, the operating envelope.

- :mod:`~cranesense.doe.space`: the design factors, their default ranges, ``--range`` syntax;
- :mod:`~cranesense.doe.designs`: the paper's full factorial and Latin hypercubes;
- :mod:`~cranesense.doe.runner`: a chunk of runs simulated (on a worker);
- :mod:`~cranesense.doe.parallel`: this process, local processes or a Dask cluster;
- :mod:`~cranesense.doe.dataset`: the dataset folder, resumable (``docs/dataset.md``);
- :mod:`~cranesense.doe.pca`, :mod:`~cranesense.doe.figures`: the ``doe-report``;
- :mod:`~cranesense.doe.envelope`: the safe operating envelope.

Submodules are imported on use, so the envelope does not pay for pyarrow or Dask.
"""
