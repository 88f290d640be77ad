# python -m pipeline study=<name> scale=<smoke|quick|paper> system=<seal|...>
#   executor=<local|distributed|slurm> results_dir=PATH seed=N figures_only=<bool> repair=<bool> [key=value ...]
defaults:
  - base_config
  - system: seal
  - executor: local
  - study: convergence
  - scale: quick
  # per-study sizes of a scale: conf/study_scale/<study>_<scale>.yaml
  - optional study_scale: ${study}_${scale}
  - override hydra/job_logging: pipeline
  - _self_

hydra:
  # Hydra writes nothing into results_dir (no .hydra/, no log file): a refused run leaves no files.
  # The engine writes config.yaml and run.log there once the run is checked and holds the lock.
  run:
    dir: .
  sweep:
    dir: ${results_dir}/multirun
    subdir: ${hydra.job.override_dirname}
  output_subdir: null
  job:
    chdir: false
    config:
      override_dirname:
        # where and how a job runs is not what it computes: the executor's keys stay out of the folder names
        exclude_keys: [results_dir, executor, executor.n_workers, executor.threads_per_worker, executor.memory_limit,
                       executor.address, executor.connect_timeout, executor.jobs, executor.cores, executor.processes,
                       executor.memory, executor.walltime, executor.queue, executor.account,
                       executor.job_extra_directives, executor.python, executor.local_directory,
                       executor.log_directory, executor.interface, executor.death_timeout,
                       progress, progress_interval, figures_only, repair, cache_dir]
