"""rawslam-exp: experiment framework for HDR Gaussian-splatting SLAM."""
