# python -m pipeline study=<name> scale=<smoke|quick|paper> system=<seal|...>
#   executor=<local|distributed> results_dir=PATH seed=N figures_only=<bool> [key=value ...]
defaults:
  - base_config
  - system: seal
  - executor: local
  - study: convergence
  - scale: quick
  # per-study sizes of a scale: conf/study_scale/<study>_<scale>.yaml
  - optional study_scale: ${study}_${scale}
  - _self_

hydra:
  run:
    dir: ${results_dir}
  sweep:
    dir: ${results_dir}/multirun
    subdir: ${hydra.job.override_dirname}
  output_subdir: .hydra
  job:
    chdir: false
    config:
      override_dirname:
        exclude_keys: [results_dir, executor, executor.n_workers, executor.address, progress, figures_only, cache_dir]
