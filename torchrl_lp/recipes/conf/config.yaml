# torchrl-lp training recipe. Override anything on the command line, e.g.
#   torchrl-lp-train env=cliff algo=ql gamma=0.9 seed=3 train.episodes=2000   (in a clone: python recipes/train.py ...)
defaults:
  - _self_             # first: the per-(env, algo family) settings (env_algo/, e.g. doom_mc.yaml) override this file's
  - algo: ql_lp        # ql | mc | ppo (conf/algo/), and <family>_lp: the same with algo.loop_penalty=true
  - env: cliff         # after algo: algo/<family>.yaml's defaults read the env's name (env_algo/${env}_<family>)
  - collector: sync    # sync | multisync | ray (conf/collector/)
  - override hydra/job_logging: stdout  # no train.log: a refused second run must not touch the first one's folder

seed: 0
gamma: 1.0            # 1.0 optimises the success rate itself
resume: false         # continue from hydra.run.dir's checkpoint.pt
overwrite: false      # replace a finished (or failed) run in the same run directory; without it, a non-empty one is refused
logger: csv           # csv | tensorboard | wandb
progress: true        # tqdm bar
plots: true
torch_threads: 1
device: cpu           # auto | cpu | cuda | cuda:<index>: networks, losses, optimisers and training batches (envs stay on the CPU)

train:
  episodes: 1000      # training episodes in total
  num_envs: 8         # episodes collected per iteration, one per env, with one policy (1: purely online)

eval:
  every: 1            # evaluate after every N updates (the paper: after every training episode)
  episodes: 10        # the paper tests ten episodes
  num_envs: 10
  final_episodes: 1000
  final_num_envs: 100
  exploration: deterministic  # deterministic: the greedy action / the policy's mode; random: PPO's sampled actions

checkpoint:
  every: 50           # updates between checkpoints (and always at the end)

hydra:
  # One folder per override set: outputs/<env>/<algo>_gamma<g>/[<other overrides>/]seed<k>, so runs that differ in any
  # setting never share a directory (e.g. outputs/cliff/ql_gamma1.0/algo.lr:0.01/seed0).
  run:
    dir: outputs/${env.name}/${algo.name}_gamma${gamma}/${hydra.job.override_dirname}/seed${seed}
  sweep:
    dir: outputs
    subdir: ${env.name}/${algo.name}_gamma${gamma}/${hydra.job.override_dirname}/seed${seed}
  output_subdir: null   # no .hydra/: train() writes the resolved config.yaml only after the run directory is accepted
  job:
    chdir: false
    config:
      override_dirname:
        kv_sep: ":"     # e.g. algo.lr:0.01+train.episodes:2000: no "=" or ",", so the path itself is a valid override value
        item_sep: "+"
        # Already in the path (env, algo, gamma, seed; algo.loop_penalty in algo.name: algo=ql_lp and algo=ql
        # algo.loop_penalty=true are one run), or not changing the run's results (resume and overwrite reuse its
        # folder; a rerun that differs only in these is refused, never mixed in).
        exclude_keys: [env, algo, algo.loop_penalty, gamma, seed, resume, overwrite, progress, plots, logger, torch_threads]
  help:
    app_name: torchrl-lp-train
    template: |
      torchrl-lp-train (python recipes/train.py in a clone): train one run (or a hydra multirun, -m) of a Loop-Penalty
      or baseline agent.

      Usage: torchrl-lp-train [--config-dir MY_CONF] [KEY=VALUE ...]   e.g. env=cliff algo=ql_lp gamma=1.0 seed=0

      == Choices ==
      env: ${recipe_choices:env}
      algo: ${recipe_choices:algo}
      collector: ${recipe_choices:collector}
      logger: ${recipe_choices:logger}

      A run lands in outputs/<env>/<algo>_gamma<g>/[<other overrides>/]seed<k>/ (results.json, checkpoint.pt, config.yaml,
      scalars, plots); a non-empty run directory is refused unless resume=true or overwrite=true.

      == Config (override any key) ==
      $CONFIG
