# One TorchRL Collector in the training process (doom/grasp: train.num_envs engines in one batched env, no workers).
name: sync
num_workers: 1
ray_address: null
worker_cpus: null
