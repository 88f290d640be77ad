# A dask LocalCluster on this machine: one single-threaded worker process per core.
defaults:
  - executor_schema
  - _self_
name: local
n_workers: 2
threads_per_worker: 1
