# torchrl-lp-evaluate (python recipes/evaluate.py in a clone): evaluate a run's checkpoint again and record a few
# episodes, e.g.  torchrl-lp-evaluate run_dir=outputs/cliff/ql_lp_gamma1.0/seed0 episodes=100 video=true
run_dir: ???          # a run directory of torchrl-lp-train (holds config.yaml and checkpoint.pt)
episodes: 100         # evaluation episodes (the Wilson interval's trials)
num_envs: 10          # sub-envs of the evaluation env (engine envs start one engine each: keep it small there)
seed: 0               # the evaluation's seed
exploration: null     # deterministic | random; null: the run's eval.exploration
video: false          # record video_episodes episodes into <run_dir>/evaluate.mp4 (a GIF without imageio-ffmpeg)
video_episodes: 3
logger: csv           # csv | tensorboard | wandb: logs the settings (tensorboard: the video too, in <run_dir>/evaluate/)

hydra:
  run:
    dir: ${run_dir}   # hydra writes nothing of its own: no .hydra/, no log file
  output_subdir: null
  job:
    chdir: false
defaults:
  - override hydra/job_logging: stdout
  - _self_
