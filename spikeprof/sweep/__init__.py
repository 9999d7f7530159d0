"""Sweeps: variants x seeds, each trial trained, evaluated and profiled, on Ray Tune; statistics
across seeds with bootstrap confidence intervals.

- :mod:`~spikeprof.sweep.grid`: the sweep's spec (``sweep.json``), its grid and folders;
- :mod:`~spikeprof.sweep.trial`: one trial, the unit of work (train, evaluate, profile);
- :mod:`~spikeprof.sweep.runner`: Ray (local or a cluster) and Tune: run, retry, record failures;
- :mod:`~spikeprof.sweep.progress`: the progress view;
- :mod:`~spikeprof.sweep.stats`: mean, IQM, stratified bootstrap intervals, paired differences;
- :mod:`~spikeprof.sweep.aggregate`: ``sweep.csv``, ``aggregate.csv``, ``aggregate_layers.csv``,
  ``compare.csv``;
- :mod:`~spikeprof.sweep.plots`: the sweep's PNGs.

Ray is imported only by the runner, so aggregating needs no Ray.
"""
