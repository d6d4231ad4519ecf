# One TorchRL Collector in the training process (engine envs with train.num_envs > 1 step in a ParallelEnv).
name: sync
num_workers: 1
ray_address: null
worker_cpus: null
