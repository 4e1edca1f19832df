"""Command-line tools: the ros2-like verbs, sweeps, studies and their Dask cluster, the Foxglove layout."""
