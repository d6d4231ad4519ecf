"""Train one run: ``python recipes/train.py env=cliff algo=ql_lp gamma=1.0 seed=0``.

Seeds in one go: ``python recipes/train.py -m seed=0,1,2,3,4``. Resume a killed run: add ``resume=true`` with the same
``hydra.run.dir``. Each run's directory holds the resolved config (``.hydra/``), scalars (CSV), ``checkpoint.pt``,
``results.json`` and plots.
"""

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from torchrl_lp.training import train


@hydra.main(config_path="conf", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> float:
    results = train(cfg, HydraConfig.get().runtime.output_dir)
    print(f"{cfg.env.name}/{cfg.algo.name} gamma={cfg.gamma} seed={cfg.seed}: success {results['success_rate']:.3f} "
          f"[{results['ci_low']:.3f}, {results['ci_high']:.3f}] over {results['eval_episodes']} episodes")
    return results["success_rate"]


if __name__ == "__main__":
    main()
