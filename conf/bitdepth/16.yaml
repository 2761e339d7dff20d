defaults:
  - bitdepth_schema

bits: 16
alpha_threshold: 1.5259021896696422e-05  # 1/65535
