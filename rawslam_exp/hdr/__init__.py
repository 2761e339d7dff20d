"""The paper's HDR module: colour parameterisations, pixel transforms and photometric objectives."""
from .bitdepth import alpha_threshold_for_bits, mask_thresholds, radiance_matched_threshold
from .color import (C0, COLOR_PARAMS, FEATURE_LR, ColorParam, LinearColor, LogColor, MLPColor, log_color_activation,
                    log_color_init, make_color_param, rgb_to_sh, sh_to_rgb)
from .loss import (PHOTOMETRIC_LOSSES, TRACKING_WEIGHTINGS, PhotometricConfig, depth_l1, exposure_corrected_render,
                   l1_loss, mapping_loss, masked_mean, mapping_photometric_loss, monogs_edge_mask, reinhard_l1_loss,
                   rgb_boundary_mask, scharr_gradient_magnitude, scharr_weight, ssim_combination, ssim_dissimilarity,
                   ssim_loss, ssim_map, tracking_loss, tracking_photometric_loss, tracking_pixel_weights)
from .tonemap import exposure_affine, reinhard, tonemap_for_ssim
from .fused import FusedPhotometric, PhotometricTarget, fused_photometric, photometric_target

__all__ = [
    "alpha_threshold_for_bits", "mask_thresholds", "radiance_matched_threshold",
    "C0", "COLOR_PARAMS", "FEATURE_LR", "ColorParam", "LinearColor", "LogColor", "MLPColor", "log_color_activation",
    "log_color_init", "make_color_param", "rgb_to_sh", "sh_to_rgb",
    "PHOTOMETRIC_LOSSES", "TRACKING_WEIGHTINGS", "PhotometricConfig", "depth_l1", "exposure_corrected_render",
    "l1_loss", "mapping_loss", "masked_mean", "mapping_photometric_loss", "monogs_edge_mask", "reinhard_l1_loss", "rgb_boundary_mask",
    "scharr_gradient_magnitude", "scharr_weight", "ssim_combination", "ssim_dissimilarity", "ssim_loss", "ssim_map",
    "tracking_loss", "tracking_photometric_loss", "tracking_pixel_weights",
    "exposure_affine", "reinhard", "tonemap_for_ssim",
    "FusedPhotometric", "PhotometricTarget", "fused_photometric", "photometric_target",
]
