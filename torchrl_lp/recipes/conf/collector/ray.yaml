# TorchRL's RayCollector: num_workers Ray actors, each running train.num_envs / num_workers envs and its own copy of the
# policy. Needs: pip install 'torchrl-lp[ray]'. Usage: collector=ray collector.num_workers=4 train.num_envs=4
name: ray
num_workers: 2
ray_address: null     # an existing cluster, e.g. "auto" or "ray://head:10001"; null starts a local Ray instance
                      # with this machine's CPUs and no dashboard
worker_cpus: null     # CPUs per actor; null: 1 on a cluster, locally the machine's CPUs shared by the workers (<= 1)
