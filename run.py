"""Train one agent: ``python run.py algo=sac task=reacher-hard mask=critic seed=3``.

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
    validate(cfg)
    summary = train(cfg, Path(HydraConfig.get().runtime.output_dir))
    return summary["final_return"]


if __name__ == "__main__":
    main()
