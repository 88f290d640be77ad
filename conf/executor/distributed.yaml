# An existing dask scheduler: executor=distributed executor.address=tcp://HOST:PORT
defaults:
  - executor_schema
  - _self_
name: distributed
address: null
