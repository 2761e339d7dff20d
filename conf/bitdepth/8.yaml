defaults:
  - bitdepth_schema

bits: 8
alpha_threshold: 0.00392156862745098  # 1/255
