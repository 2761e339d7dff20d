"""rawslam-exp's Hydra launcher plugin (Hydra discovers launchers only inside the ``hydra_plugins`` package)."""
