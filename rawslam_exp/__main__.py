"""``python -m rawslam_exp [overrides]``: compose a configuration with Hydra and run it."""
import sys

import hydra
from omegaconf import DictConfig

from rawslam_exp.compose import register_configs
from rawslam_exp.config import normalize_overrides

register_configs()


@hydra.main(version_base="1.3", config_path="../conf", config_name="config")
def main(cfg: DictConfig) -> None:
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    from rawslam_exp.app import is_crash, run_job  # imported late so --help and tab completion stay fast
    from rawslam_exp.console import console

    try:
        summary = run_job(cfg)
    except (ValueError, FileNotFoundError, NotImplementedError) as exc:
        # Bad input or a bad value: one line naming the file or key. A sweep goes on with its other jobs.
        console.print(f"[red]error:[/red] {exc}")
        if HydraConfig.get().mode != RunMode.MULTIRUN:
            raise SystemExit(2) from None
        return
    # A single run whose every seed crashed (an exception or a killed process) is an error; failure by the rule
    # or an early stop is a result (exit 0). A multirun decides at its end (report/callback.py), after every job.
    if HydraConfig.get().mode != RunMode.MULTIRUN and summary and all(is_crash(row) for row in summary):
        console.print(f"[red]every seed crashed[/red] ({', '.join(str(r['seed']) for r in summary)}); "
                      f"see each seed dir's traceback.txt")
        raise SystemExit(1)


if __name__ == "__main__":
    sys.argv[1:] = normalize_overrides(sys.argv[1:])
    main()
