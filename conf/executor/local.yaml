# A dask LocalCluster on this machine: n_workers single-threaded worker processes (2 by default: set your cores).
defaults:
  - executor_schema
  - _self_
name: local
n_workers: 2
threads_per_worker: 1
