"""Train one run: ``torchrl-lp-train env=cliff algo=ql_lp gamma=1.0 seed=0`` (in a clone: ``python recipes/train.py``,
or ``python -m torchrl_lp.recipes.train``).

Seeds in one go: ``torchrl-lp-train -m seed=0,1,2,3,4``. Each override set gets its own directory,
``outputs/<env>/<algo>_gamma<g>/[<other overrides>/]seed<k>/``, holding the resolved ``config.yaml``, scalars (CSV),
``checkpoint.pt``, ``results.json`` and plots. A non-empty run directory is refused: add ``resume=true`` to continue a
killed run, or ``overwrite=true`` to start it again. ``--config-dir my_conf`` adds a config folder of your own
(``my_conf/env/my_env.yaml``: ``env=my_env``); ``--help`` lists every choice.
"""

from pathlib import Path

import hydra
from hydra.core.config_store import ConfigStore
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from torchrl_lp.recipes import CONFIG_DIR
from torchrl_lp.training import train
from torchrl_lp.training.loggers import LOGGERS
from torchrl_lp.training.run_dir import RESULTS_FILE

REFUSED_ERR = "error: {refused}"


def recipe_choices(group: str) -> str:
    """The choices of a config group for ``--help``: its yaml files and the aliases registered in code (``algo=ql_lp``:
    :mod:`torchrl_lp.training.configs`; the loggers: :data:`LOGGERS`).

    Examples:
        >>> recipe_choices("collector")
        'multisync | ray | sync'
    """
    if group == "logger":
        return " | ".join(LOGGERS)
    registered = ConfigStore.instance().repo.get(group, {})
    return " | ".join(
        sorted({path.stem for path in (CONFIG_DIR / group).glob("*.yaml")} | {Path(name).stem for name in registered})
    )


OmegaConf.register_new_resolver("recipe_choices", recipe_choices, replace=True)


@hydra.main(config_path=str(CONFIG_DIR), config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> float:
    hydra_cfg = HydraConfig.get()
    run_dir = Path(hydra_cfg.runtime.output_dir)
    print(f"run dir: {run_dir}")
    try:
        results = train(cfg, run_dir)
    except FileExistsError as refused:
        if hydra_cfg.mode == RunMode.MULTIRUN:
            raise  # hydra runs the sweep's other jobs, then reports this one
        raise SystemExit(REFUSED_ERR.format(refused=refused)) from None  # its message says what to do: no traceback
    print(
        f"{cfg.env.name}/{cfg.algo.name} gamma={cfg.gamma} seed={cfg.seed}: success {results['success_rate']:.3f} "
        f"[{results['ci_low']:.3f}, {results['ci_high']:.3f}] over {results['eval_episodes']} episodes -> "
        f"{run_dir / RESULTS_FILE}"
    )
    return results["success_rate"]


if __name__ == "__main__":
    main()
