# Contract metric names (DESIGN.md, MLflow record) -> how the tables print them. `better` sets the rank
# direction; `digits` the rounding of .tex/.md (the .csv is unrounded).
ate_rmse_cm:     {label: "ATE RMSE (cm)",  tex: "\\textbf{ATE RMSE} (cm)",     better: lower,  digits: 2}
ate_rmse_kf_cm:  {label: "ATE RMSE KF (cm)", tex: "\\textbf{ATE RMSE} KF (cm)", better: lower, digits: 2}
ate_mean_cm:     {label: "ATE mean (cm)",  tex: "\\textbf{ATE mean} (cm)",     better: lower,  digits: 2}
ate_paper_cm:    {label: "ATE (cm, backbone's protocol)", tex: "\\textbf{ATE} (cm)", better: lower, digits: 2}
psnr:            {label: "PSNR (dB)",      tex: "\\textbf{PSNR} (dB)",         better: higher, digits: 2}
ssim:            {label: "SSIM",           tex: "\\textbf{SSIM}",              better: higher, digits: 3}
lpips:           {label: "LPIPS",          tex: "\\textbf{LPIPS}",             better: lower,  digits: 3}
psnr_mu:         {label: "PSNR-µ (dB)",    tex: "\\textbf{PSNR-$\\mu$} (dB)",  better: higher, digits: 2}
psnr_mu_clean:   {label: "PSNR-µ clean (dB)", tex: "\\textbf{PSNR-$\\mu$} clean (dB)", better: higher, digits: 2}
# The paper's Depth L1 averages over all pixels (DESIGN.md, Evaluation): depth_l1_all_cm is the comparable one.
depth_l1_all_cm: {label: "Depth L1 (cm)",  tex: "\\textbf{Depth $L_1$} (cm)",  better: lower,  digits: 2}
depth_l1_cm:     {label: "Depth L1 valid (cm)", tex: "\\textbf{Depth $L_1$} valid (cm)", better: lower, digits: 2}
fps:             {label: "FPS",            tex: "\\textbf{FPS}",               better: higher, digits: 2}
n_gaussians:     {label: "Gaussians",      tex: "Gaussians",                   better: lower,  digits: 0}
