# recipes/evaluate.py: evaluate a run's checkpoint again and record a few episodes, e.g.
#   python recipes/evaluate.py run_dir=outputs/cliff/ql_lp_gamma1.0/seed0 episodes=100 video=true
run_dir: ???          # a run directory of recipes/train.py (holds config.yaml and checkpoint.pt)
episodes: 100         # evaluation episodes (the Wilson interval's trials)
num_envs: 10          # sub-envs of the evaluation env (engine envs start one engine each: keep it small there)
seed: 0               # the evaluation's seed
exploration: null     # deterministic | random; null: the run's eval.exploration
video: false          # record video_episodes episodes with TorchRL's VideoRecorder
video_episodes: 3
logger: csv           # csv | tensorboard | wandb: receives the video (csv: <run_dir>/evaluate/videos/episodes_0.pt)

hydra:
  run:
    dir: ${run_dir}   # hydra writes nothing of its own: no .hydra/, no log file
  output_subdir: null
  job:
    chdir: false
defaults:
  - override hydra/job_logging: stdout
  - _self_
