# torchrl-lp training recipe. Override anything on the command line, e.g.
#   python recipes/train.py env=cliff algo=ql gamma=0.9 seed=3 train.episodes=2000
defaults:
  - env: cliff
  - algo: ql_lp
  - collector: sync    # sync | multisync | ray (conf/collector/)
  - _self_
  - optional env_algo: ${env}_${algo}   # per-(env, algo) settings (e.g. doom_mc.yaml) override this file's

seed: 0
gamma: 1.0            # 1.0 optimises the success rate itself
resume: false         # continue from hydra.run.dir's checkpoint.pt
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
  run:
    dir: outputs/${env.name}/${algo.name}_gamma${gamma}/seed${seed}
  sweep:
    dir: multirun/${env.name}/${algo.name}_gamma${gamma}
    subdir: seed${seed}
  job:
    chdir: false
