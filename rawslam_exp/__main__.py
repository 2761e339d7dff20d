"""``python -m rawslam_exp [overrides]``: compose a configuration with Hydra and run it."""
import sys

import hydra
from omegaconf import DictConfig

from rawslam_exp.config import normalize_overrides, register_configs

register_configs()


@hydra.main(version_base="1.3", config_path="../conf", config_name="config")
def main(cfg: DictConfig) -> None:
    from rawslam_exp.app import run_job  # imported late so --help and tab completion stay fast

    run_job(cfg)


if __name__ == "__main__":
    sys.argv[1:] = normalize_overrides(sys.argv[1:])
    main()
