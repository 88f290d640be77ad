# dask workers in SLURM jobs (dask-jobqueue's SLURMCluster), started, kept and cancelled by the run; the
# driver (scheduler and store writer) runs where the command runs: a login node, or a job of its own.
#   executor=slurm executor.jobs=32 executor.queue=normal executor.walltime=04:00:00
defaults:
  - executor_schema
  - _self_
name: slurm
jobs: 2
cores: 1
processes: 1
memory: 4GiB
walltime: "01:00:00"
queue: null
account: null
job_extra_directives: []
python: null
local_directory: null
log_directory: null
interface: null
death_timeout: 60
# a queue can hold jobs for a while: the wait for the first worker before giving up
connect_timeout: 300
