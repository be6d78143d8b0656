"""Entry point of the §6 controlled studies.

    python study.py study=linear_regression
    python study.py study=toy_mdp study.temperature=10
    python study.py -m study=toy_mdp study.temperature=1,10,50

See docs/studies.md for every config key and output file.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only, never a window

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from absmask_rl.studies import run_study


@hydra.main(config_path="absmask_rl/studies/conf", config_name="config", version_base=None)
def main(cfg: DictConfig) -> None:
    run_study(cfg, Path(HydraConfig.get().runtime.output_dir))


if __name__ == "__main__":
    main()
