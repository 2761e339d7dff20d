"""The paper's HDR module: colour parameterisations, pixel transforms and photometric objectives."""
from .color import (C0, COLOR_PARAMS, FEATURE_LR, ColorParam, LinearColor, LogColor, MLPColor, log_color_activation,
                    log_color_init, make_color_param, rgb_to_sh, sh_to_rgb)
from .loss import (PIXEL_TRANSFORMS, TRACKING_WEIGHTINGS, PhotometricConfig, depth_l1, l1_loss, mapping_loss,
                   mapping_photometric_loss, monogs_edge_mask, photometric_residual, reinhard_l1_loss,
                   rgb_boundary_mask, scharr_gradient_magnitude, scharr_weight, ssim_dissimilarity, ssim_map, ssim_term,
                   tracking_loss, tracking_photometric_loss, tracking_pixel_weights)
from .tonemap import exposure_affine, reinhard, tonemap_for_ssim

__all__ = [
    "C0", "COLOR_PARAMS", "FEATURE_LR", "ColorParam", "LinearColor", "LogColor", "MLPColor", "log_color_activation",
    "log_color_init", "make_color_param", "rgb_to_sh", "sh_to_rgb",
    "PIXEL_TRANSFORMS", "TRACKING_WEIGHTINGS", "PhotometricConfig", "depth_l1", "l1_loss", "mapping_loss",
    "mapping_photometric_loss", "monogs_edge_mask", "photometric_residual", "reinhard_l1_loss", "rgb_boundary_mask",
    "scharr_gradient_magnitude", "scharr_weight", "ssim_dissimilarity", "ssim_map", "ssim_term", "tracking_loss",
    "tracking_photometric_loss", "tracking_pixel_weights",
    "exposure_affine", "reinhard", "tonemap_for_ssim",
]
