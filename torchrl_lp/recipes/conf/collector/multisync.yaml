# TorchRL's MultiSyncCollector: num_workers processes on this machine, each running train.num_envs / num_workers envs
# and its own copy of the policy (weights sent after every update). Usage: collector=multisync collector.num_workers=2
name: multisync
num_workers: 2
ray_address: null
worker_cpus: null
