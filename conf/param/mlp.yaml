defaults:
  - param_schema

name: mlp
