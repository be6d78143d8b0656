"""Train one agent: ``python run.py algo=sac task=reacher-hard mask=critic seed=3``; ten seeds in
one process: ``python run.py task=reacher-hard batch_seeds=10``.

``python run.py --help`` lists the config groups and their choices; ``-m`` runs a Hydra sweep.
"""

from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from absmask_rl.config import validate
from absmask_rl.train import train


@hydra.main(config_path="conf", config_name="config", version_base=None)
def main(cfg: DictConfig) -> float | None:
    """Returns the mean final evaluation return of the job's seeds (what Hydra sweepers optimise)."""
    validate(cfg)
    summaries = train(cfg, Path(HydraConfig.get().runtime.output_dir))
    finals = [s["final_return"] for s in summaries if s["final_return"] is not None]
    return sum(finals) / len(finals) if finals else None


if __name__ == "__main__":
    main()
