"""rawslam-exp: experiment framework for HDR Gaussian-splatting SLAM."""
import os

# torch and numba each bring an OpenMP runtime; with the default spin-waiting one steals the cores from the
# other (measured: rasterizer fwd+bwd 45 ms passive vs 90 ms spinning). Must be set before torch loads.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
